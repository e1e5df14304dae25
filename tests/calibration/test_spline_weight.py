"""The splined lens's curvature weight chosen by leave-one-view-out (calibration.spline_weight).

Oracles: the linearised held-out error of a view against the view actually left out — the
lens calibrated again on the other views, the view's pose alone fitted to its corners
(:func:`calibration.lens_selection.heldout_poses`) — and the true projection of a rendered
lens that no parametric model fits (:class:`tests.calibration.test_splined.DecentredFisheye`).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_camera
from calibration.calibrate import free_parameters
from calibration.lens_selection import heldout_poses
from calibration.refine import Observations, refine
from calibration.spline_weight import weight_curve
from calibration.splined import curvature_weight, has_weight, with_weight
from tests.calibration.test_splined import SIZE, DecentredFisheye, rendered_views


@pytest.fixture(scope="module")
def views():
    return rendered_views(DecentredFisheye(), 14, np.random.default_rng(5))


def test_weight_in_the_lens_name():
    """The weight a name gives is the one the regularisation uses; a name without one is
    left to the choice."""
    name = with_weight("splined-16x9-fov71.7x43.8", 0.03)
    assert name == "splined-16x9-fov71.7x43.8-curv0.03" and has_weight(name)
    assert curvature_weight(name) == pytest.approx(0.03)
    assert with_weight(name, 0.3) == "splined-16x9-fov71.7x43.8-curv0.3"
    assert not has_weight("splined-16x9-fov71.7x43.8")


@pytest.mark.slow
def test_linearised_heldout_error_matches_views_left_out(views):
    """Linearised at the solution of each of two weights a decade either side of the
    default, the leave-one-view-out RMS of two views against a calibration without each
    view: within 3 %; and the fit RMS the curve predicts at a weight from the default's
    solution against the calibration at that weight: within 1 %.  Not view 5 at 0.01,
    which alone covers a corner: there the core and the field trade along a flat valley
    (cx moves 48 px) and the linearisation is optimistic (0.43 against 0.60 px), the reason
    the choice takes the stiffest weight within 1 se."""
    objs, imgs, _, _ = views
    obs = Observations.from_lists(objs, imgs)
    everyone = [np.ones(len(x), bool) for x in objs]

    def curve_at(lens, weights):
        fit = calibrate_camera(objs, imgs, SIZE, lens=lens, flat_board=True)
        free = free_parameters("mao2004", fit.camera.lens)
        res = refine(obs, fit.camera.params, fit.rvecs, fit.tvecs, free, lens=fit.camera.lens)
        return fit, weight_curve(obs, res, free, None, fit.camera.lens, SIZE,
                                 weights=weights, scored=everyone)

    default, curve = curve_at("splined-10x6-curv0.1", np.array([0.01, 0.1, 1.0]))
    lens = default.camera.lens
    for j, w in ((0, 0.01), (2, 1.0)):
        fit, own = curve_at(with_weight(lens, w), np.array([w]))
        assert curve.fit_rms[j] == pytest.approx(fit.rms, rel=0.01), w
        assert own.fit_rms[0] == pytest.approx(fit.rms, rel=1e-4), w
        for v in (0, 11):
            keep = [i for i in range(len(objs)) if i != v]
            out = calibrate_camera([objs[i] for i in keep], [imgs[i] for i in keep], SIZE,
                                   lens=with_weight(lens, w), flat_board=True)
            rms = heldout_poses(out.camera, [objs[v]], [imgs[v]])[2][0]
            assert own.per_view[0, v] == pytest.approx(rms, rel=0.03), (w, v)


@pytest.mark.slow
def test_auto_chooses_the_splined_lens_only_where_it_predicts_better():
    """``lens="auto"`` over every candidate: not the splined lens on a plain k1k2p1p2 camera
    (measured held-out 0.484 px against k1k2p1p2's 0.418), the splined lens on the decentred
    fisheye no parametric lens fits (0.482 against fisheye's 1.476), each time with every
    parametric lens's held-out excess over it beyond their standard error."""
    from calibration.lens_selection import ALL_CANDIDATES, select_lens
    from rig.synth.paper_sim import simulate_views
    from tests.calibration.test_lens_selection import SELECTION_CAMERAS

    cam = SELECTION_CAMERAS["k1k2p1p2"]
    objs, imgs, *_ = simulate_views(cam, 15, 0.3, np.random.default_rng(0))
    plain = select_lens(objs, imgs, cam.image_size, candidates=ALL_CANDIDATES, loss="huber")
    rows = {s.lens: s for s in plain.scores}
    assert plain.lens == "k1k2p1p2", plain.table()
    assert rows["splined"].heldout_rms > rows["k1k2p1p2"].heldout_rms, plain.table()

    objs, imgs, _, _ = rendered_views(DecentredFisheye(), 20, np.random.default_rng(11))
    wide = select_lens(objs, imgs, SIZE, candidates=ALL_CANDIDATES, loss="huber")
    assert wide.lens == "splined", wide.table()
    for s in wide.scores:
        if s.lens != "splined" and s.status == "ok":
            assert s.excess > max(s.excess_se, 0.005 * wide.scores[-1].heldout_rms), s.lens
    assert "splined" in wide.table() and "<- chosen" in wide.table()
