"""The interpolant chosen per track, and the instants left out, against a known motion.

Corners are a 9×6 grid moved rigidly in the image by a known function of time (so the true
corners at any instant are known) plus Gaussian noise; the grid's fourth differences are
exactly zero, so the corners' noise read off the board is the noise drawn.
"""

from __future__ import annotations

import numpy as np
import pytest

from rig.detection.interpolation import (
    CANDIDATES,
    choose_interpolant,
    pair_interpolated,
    poly_weights,
    spatial_noise,
)
from rig.stereo.sync import Track

FPS = 30.0
GRID = np.stack(np.meshgrid(np.arange(9), np.arange(6)), axis=-1).reshape(-1, 2) * 40.0
OBJECT_POINTS = np.column_stack([GRID / 1000.0, np.zeros(len(GRID))])


def _corners(motion, t):
    """(N, 2) corners at instant t: the grid turned by angle a and moved to (x, y)."""
    x, y, a = motion(t)
    c, s = np.cos(a), np.sin(a)
    return GRID @ np.array([[c, s], [-s, c]]) + [200.0 + x, 150.0 + y]


def _track(motion, n=120, sigma=0.02, seed=0, times=None, stamps=None) -> Track:
    """Corners at ``times`` (the true instants, left timeline) stamped ``stamps``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS if times is None else times
    ids = [np.arange(len(GRID)) for _ in t]
    return Track(t if stamps is None else stamps, ids,
                 [_corners(motion, tk) + rng.normal(0, sigma, GRID.shape) for tk in t])


def _left(n=120):
    t = np.arange(n) / FPS
    return Track(t, [np.arange(len(GRID)) for _ in t], [_corners(lambda s: (0, 0, 0), tk)
                                                         for tk in t])


def _true_error(right, motion, offset, name):
    """RMS error (px per coordinate) of candidate ``name`` at the left instants."""
    _, n, d = next(c for c in CANDIDATES if c[0] == name)
    err = []
    uv = np.stack(right.corners)
    for tq in _left().times + offset:
        k = int(np.searchsorted(right.times, tq, side="right")) - 1
        nodes = np.arange(k - n // 2 + 1, k + n // 2 + 1)
        if nodes[0] < 0 or nodes[-1] >= len(right.times):
            continue
        w = poly_weights(right.times[nodes], tq, d, 1 / FPS)[0]
        err.append(np.einsum("f,fnd->nd", w, uv[nodes]) - _corners(motion, tq))
    return float(np.sqrt(np.mean(np.concatenate(err) ** 2)))


SMOOTH = (lambda t: (60 * np.sin(2.1 * t), 40 * np.cos(1.3 * t), 0.1 * np.sin(t)), 0.01)
TREMOR = (lambda t: (60 * np.sin(2.1 * t) + 3 * np.sin(2 * np.pi * 6 * t),
                     40 * np.cos(1.3 * t), 0.2 * np.sin(3 * t)), 0.005)
NOISY_LINE = (lambda t: (150 * t, 20 * t, 0.0), 0.3)


@pytest.mark.parametrize("motion, sigma, spread", [(*SMOOTH, 3.0), (*TREMOR, 3.0),
                                                   (*NOISY_LINE, 1.25)],
                         ids=["smooth", "tremor", "noisy line"])
def test_the_chosen_interpolant_is_about_the_best_and_its_error_predicted(motion, sigma,
                                                                          spread):
    offset = 0.4 / FPS
    right = _track(motion, sigma=sigma)
    choice = choose_interpolant(right, _left().times + offset,
                                noise_px=spatial_noise(right, OBJECT_POINTS))
    true = {name: _true_error(right, motion, offset, name) for name, _, _ in CANDIDATES}
    best = min(true.values())
    assert true[choice.name] <= 1.25 * best, (choice.name, true)
    # and the prediction is an honest figure of the error it will make
    assert true[choice.name] / 1.6 <= choice.predicted_px[choice.name] <= 1.6 * true[choice.name]
    # the worst candidate is far off: the choice matters on this motion
    assert max(true.values()) >= spread * best


def test_the_motions_need_different_interpolants():
    """Not one fixed interpolant: a 6 Hz tremor takes an exact high order, the noisy line a
    low or smoothing one."""
    offset = 0.4 / FPS
    names = {}
    for key, (motion, sigma) in {"tremor": TREMOR, "line": NOISY_LINE}.items():
        right = _track(motion, sigma=sigma)
        names[key] = choose_interpolant(right, _left().times + offset,
                                        noise_px=spatial_noise(right, OBJECT_POINTS)).name
    assert names["tremor"] in ("cubic", "quintic")
    assert names["line"] in ("linear", "cubic (least squares, 6 frames)")


def test_spatial_noise_is_the_noise_drawn():
    for sigma in (0.01, 0.1):
        got = spatial_noise(_track(SMOOTH[0], sigma=sigma, seed=3), OBJECT_POINTS)
        assert got == pytest.approx(sigma, rel=0.15)


def _burst(t):
    """Steady 3 px a frame, 4× faster over 1.5 s … 2.0 s (a quick swing of the board)."""
    v = 3 * FPS
    x = v * t + 3 * v * np.clip(t - 1.5, 0.0, 0.5)
    return x, 0.0, 0.0


def test_instants_too_fast_for_the_offset_are_left_out_and_counted():
    offset, std = 0.4 / FPS, 0.02 / FPS  # σ_δ × 3 px a frame = 0.06 px; × 12 = 0.24 px
    right = _track(_burst, sigma=0.01)
    pairs, dropped, info = pair_interpolated(_left(), right, offset, std,
                                             object_points=OBJECT_POINTS, max_interp_px=1e9)
    fast = [k for k, why in dropped if "too fast for the offset" in why]
    t_q = np.array(fast) / FPS + offset  # within half a frame of the pairs' instants
    # the swing's instants, those whose interpolation window reaches into it (its edges
    # are slower), and only those
    assert info.n_fast == len(fast) >= 10
    assert np.all((t_q > 1.5 - 3 / FPS) & (t_q < 2.0 + 3 / FPS))
    assert len(pairs) + len(dropped) == 120
    assert f"{info.n_fast} instants left out, the board too fast" in info.text()
    # a known offset (σ 0) leaves none out, and so does a slower motion
    assert pair_interpolated(_left(), right, offset, 0.0, object_points=OBJECT_POINTS,
                             max_interp_px=1e9)[2].n_fast == 0
    steady = _track(lambda t: (90 * t, 0.0, 0.0), sigma=0.01)
    assert pair_interpolated(_left(), steady, offset, std, object_points=OBJECT_POINTS,
                             max_interp_px=1e9)[2].n_fast == 0


def test_instants_at_a_jerk_are_left_out_and_the_rest_are_accurate():
    """Stop-and-go: the board stops dead at 2 s and starts again at 2.5 s."""
    def stop_go(t):
        x = 150 * np.minimum(t, 2.0) + 150 * np.maximum(t - 2.5, 0.0)
        return x, 40 * np.sin(1.3 * t), 0.0

    offset = 0.4 / FPS
    right = _track(stop_go, sigma=0.01)
    pairs, dropped, info = pair_interpolated(_left(), right, offset,
                                             object_points=OBJECT_POINTS)
    jerky = np.array([k for k, why in dropped if "jerky" in why]) / FPS + offset
    assert info.n_jerky == len(jerky) >= 4
    near = np.minimum(np.abs(jerky - 2.0), np.abs(jerky - 2.5))
    assert np.all(near < 4 / FPS)  # only around the two jerks
    err = np.concatenate([p[3] - _corners(stop_go, info.instants[p[0]] + offset)
                          for p in pairs])
    assert np.sqrt(np.mean(err ** 2)) < 2 * info.max_interp_px
    # without the exclusion, the kept instants near the jerks are far worse
    _, _, every = pair_interpolated(_left(), right, offset, object_points=OBJECT_POINTS,
                                    choice=(info.choice_left, info.choice), max_interp_px=1e9)
    assert every.n_jerky == 0
    pairs = pair_interpolated(_left(), right, offset, object_points=OBJECT_POINTS,
                              choice=(info.choice_left, info.choice), max_interp_px=1e9)[0]
    worst = max(np.sqrt(np.mean((p[3] - _corners(stop_go, every.instants[p[0]] + offset))
                                ** 2)) for p in pairs)
    assert worst > 5 * info.max_interp_px


def test_pairs_halfway_cancel_the_interpolation_bias_from_the_disparity():
    """Both cameras watching one fast swaying motion (the right image a shifted copy): at
    the left frames' instants the right corners alone carry the interpolant's bias into the
    disparity; halfway between the frames both carry about the same bias, which cancels."""
    def sway(t):
        return 80 * np.sin(2 * np.pi * 1.5 * t), 30 * np.sin(2 * np.pi * 2.3 * t), 0.0

    offset = 7.0 / FPS  # right = left + δ; the right frames show the instants 0.4 frame on
    t = np.arange(120) / FPS
    left = _track(sway, sigma=0.0, times=t)
    right = _track(sway, sigma=0.0, times=t + 0.4 / FPS, stamps=t + 0.4 / FPS + offset)
    choice = choose_interpolant(right, t + offset, noise_px=0.0)
    for name in ("linear", choice.name):
        _, n, d = next(c for c in CANDIDATES if c[0] == name)
        fixed = type(choice)(name, n, d, {}, {}, 0.0, 0, 1.0)
        out = {}
        for midpoint in (False, True):
            pairs, _, info = pair_interpolated(left, right, offset, choice=(fixed, fixed),
                                               max_interp_px=1e9, midpoint=midpoint)
            disp = np.concatenate([p[3] - p[2] for p in pairs])  # truly 0
            out[midpoint] = np.sqrt(np.mean(disp ** 2))
        assert out[True] < 0.2 * out[False], (name, out)
