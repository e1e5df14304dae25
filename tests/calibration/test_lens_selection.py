"""``lens="auto"`` (issue 13, item 4): cross-validation picks the lens the views came from.

Truth: point-level views (:func:`rig.synth.paper_sim.simulate_views`) of one camera of each
lens, with coefficients that matter: fitted without noise, the next simpler candidates
miss these cameras' points by 0.17–2.1 px RMS (the paper's camera: k1k2p1p2 itself).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel, ConvergenceError
from calibration import lens_selection as ls
from calibration.errors import (
    DegenerateConfigurationError,
    InvalidInputError,
    TooFewViewsError,
)
from calibration.folds import diversity_folds, farthest_point_order
from rig.synth.paper_sim import simulate_views
from tests.calibration.test_lenses import LENS_CAMERAS

SIZE = LENS_CAMERAS["k1k2p1p2"].image_size
#: One camera per lens.  Noise-free misfits (RMS px of the full calibration, 15 views) of
#: the other candidates: k3 camera — k1k2p1p2 0.32, fisheye 0.17; rational camera —
#: k1k2p1p2 2.12, fisheye 0.78, k1k2p1p2k3 0.94; fisheye camera (85° off-axis at the
#: image corners) — k1k2p1p2 1.19, k1k2p1p2k3 0.42, rational fits it (with 4 more
#: parameters); the paper's camera — fisheye 0.015 (a tie, which goes to the paper's lens).
#: The rational lens's radial factor (1 + 0.25 r²) / (1 + 0.7 r²) is invertible over the
#: whole image (the renderer needs that).
SELECTION_CAMERAS = {
    **LENS_CAMERAS,  # the paper's camera and the fisheye of the lens tests; stronger k3 and
    # rational lenses (the lens tests' k3 and rational cameras are fitted by k1k2p1p2 and
    # by k1k2p1p2k3 to 0.02 px: within the noise, not lenses the views could tell apart)
    "k1k2p1p2k3": CameraModel(420, 421, 390, 285, dist=(-0.30, 0.02, 8e-4, -6e-4, 0.03),
                              image_size=SIZE, lens="k1k2p1p2k3"),
    "rational": CameraModel(300, 300.5, 390, 285,
                            dist=(0.25, 0.0, 4e-3, -3e-3, 0.0, 0.7, 0.0, 0.0), image_size=SIZE,
                            lens="rational"),
}


@pytest.mark.parametrize("truth", list(SELECTION_CAMERAS))
def test_auto_picks_the_true_lens(truth):
    obj, img, *_ = simulate_views(SELECTION_CAMERAS[truth], 15, 0.3, np.random.default_rng(0))
    sel = ls.select_lens(obj, img, SIZE)
    assert sel.lens == truth, sel.table()
    rows = {s.lens: s for s in sel.scores}
    assert [s.lens for s in sel.scores] == list(ls.CANDIDATES)
    assert [rows[c].n_params for c in ls.CANDIDATES] == [8, 8, 9, 12]
    chosen = rows[truth]
    # the true lens's held-out error is the noise's: √2 × 0.3 px, less the pose's 6 dof
    assert 0.38 < chosen.heldout_rms < 0.45
    margin = ls.RELATIVE_MARGIN * min(s.heldout_rms for s in sel.scores if s.status == "ok")
    assert chosen.excess <= max(chosen.excess_se, margin)
    for s in sel.scores:  # every simpler candidate was rejected for a real excess
        if s.status == "ok" and (s.n_params, ls.CANDIDATES.index(s.lens)) < \
                (chosen.n_params, ls.CANDIDATES.index(truth)):
            assert s.excess > max(s.excess_se, margin)
    doc = sel.to_dict()
    assert doc["chosen"] == truth and len(doc["table"]) == 4 and doc["n_folds"] == 5
    assert truth in sel.table() and "<- chosen" in sel.table()


def test_heldout_poses_recover_the_true_poses():
    """The pose-only fit with the true intrinsics, from the homography start: the truth."""
    for lens in ("k1k2p1p2k3", "fisheye"):
        cam = SELECTION_CAMERAS[lens]
        obj, img, rv, tv = simulate_views(cam, 4, 0.0, np.random.default_rng(3))
        rvecs, tvecs, rms = ls.heldout_poses(cam, obj, img)
        np.testing.assert_allclose(rvecs, rv, atol=1e-9)
        np.testing.assert_allclose(tvecs, tv, atol=1e-9)
        assert rms.max() < 1e-8


def test_folds_are_dealt_along_the_farthest_point_order():
    x = np.arange(10.0)[:, None]
    order = farthest_point_order(x)
    assert sorted(order) == list(range(10)) and set(order[:2]) == {0, 9}
    folds = diversity_folds(x, 3)
    assert np.bincount(folds).tolist() == [4, 3, 3]
    # the two extremes, chosen first, land in different folds; each fold spans at least
    # 4 of the 9 units (contiguous blocks of 3–4 views would span 2–3)
    assert folds[0] != folds[9]
    for k in range(3):
        assert np.ptp(x[folds == k]) >= 4
    with pytest.raises(InvalidInputError, match="n_folds"):
        diversity_folds(x, 11)


def test_a_failing_candidate_is_infeasible_not_an_error(monkeypatch):
    """A candidate whose calibration fails on a fold is a row of the table, not a crash."""
    real = ls.calibrate_camera

    def failing(objs, imgs, size, lens="k1k2p1p2", **kw):
        if lens == "rational":
            raise ConvergenceError("the refinement did not converge")
        return real(objs, imgs, size, lens=lens, **kw)

    monkeypatch.setattr(ls, "calibrate_camera", failing)
    obj, img, *_ = simulate_views(SELECTION_CAMERAS["k1k2p1p2k3"], 10, 0.3,
                                  np.random.default_rng(1))
    sel = ls.select_lens(obj, img, SIZE, n_folds=4)
    row = next(s for s in sel.scores if s.lens == "rational")
    assert row.status == "infeasible" and "fold 0" in row.reason
    assert row.to_dict()["heldout_rms_px"] is None
    assert "infeasible: fold 0" in sel.table()
    assert sel.lens != "rational"

    monkeypatch.setattr(ls, "calibrate_camera", lambda *a, **k: failing(*a, lens="rational"))
    with pytest.raises(InvalidInputError, match="every candidate"):
        ls.select_lens(obj, img, SIZE, n_folds=4)


def test_a_fold_every_lens_fails_on_is_dropped(monkeypatch):
    """Training views that no lens can calibrate (stage 1 on too few tilted boards, say)
    say nothing about the lens: that fold's views go unscored, the others decide."""
    obj, img, *_ = simulate_views(SELECTION_CAMERAS["k1k2p1p2k3"], 15, 0.3,
                                  np.random.default_rng(0))
    real = ls.calibrate_camera

    def without_view_0(objs, imgs, size, **kw):
        if not any(o is obj[0] for o in objs):
            raise DegenerateConfigurationError("eq. (12) gave non-positive 1/f²")
        return real(objs, imgs, size, **kw)

    monkeypatch.setattr(ls, "calibrate_camera", without_view_0)
    sel = ls.select_lens(obj, img, SIZE)
    k = int(sel.folds[0])
    assert list(sel.dropped) == [k] and "1/f²" in sel.dropped[k]
    assert sel.n_scored == 15 - int((sel.folds == k).sum())
    assert all(s.status == "ok" for s in sel.scores)
    assert np.isnan(sel.scores[0].per_view[sel.folds == k]).all()
    assert f"fold {k} dropped" in sel.table() and sel.to_dict()["folds_dropped"]
    assert sel.lens == "k1k2p1p2k3"


def test_too_few_views_or_bad_folds_are_named():
    obj, img, *_ = simulate_views(SELECTION_CAMERAS["k1k2p1p2"], 4, 0.3,
                                  np.random.default_rng(2))
    with pytest.raises(TooFewViewsError, match="fewer than 3"):
        ls.select_lens(obj[:3] + obj[:1], img[:3] + img[:1], SIZE, n_folds=2,
                       folds=[0, 0, 1, 1])
    with pytest.raises(TooFewViewsError, match="at least 4"):
        ls.select_lens(obj[:3], img[:3], SIZE)
    with pytest.raises(InvalidInputError, match="folds"):
        ls.select_lens(obj, img, SIZE, folds=[0, 0, 2, 2])
    with pytest.raises(InvalidInputError, match="candidates"):
        ls.select_lens(obj, img, SIZE, candidates=("kb8",))
