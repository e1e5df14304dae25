"""Tables 1 and 2 of Mao, Zou & Zhu (2004) on Zhang's real data (views 1–2 … 1–5).

The truth is the paper's printed table (transcribed in ../shared/reference/paper-results.md).
Zhang's program stopped a little short of the optimum, hence the looser k2 there.
"""

import numpy as np
import pytest

from calibration import calibrate_camera

# columns: fx fy cx cy skew k1 k2 p1 p2 S̄ σ(S)
TABLE = {
    (2, "zhang2000"): (830.469, 830.242, 307.032, 206.551, 0.0, -0.226881, 0.193933, None, None,
                       0.260595, 0.137978),
    (2, "mao2004"): (819.854, 819.373, 308.674, 207.579, None, -0.220912, 0.173415, 0.0013460,
                     -0.0003369, 0.259930, 0.130305),
    (3, "zhang2000"): (831.538, 831.441, 305.309, 207.094, 0.33608, -0.229593, 0.197292, None,
                       None, 0.345447, 0.189039),
    (3, "mao2004"): (829.348, 829.099, 306.191, 208.353, None, -0.227774, 0.181919, 0.0011397,
                     -0.0002191, 0.344805, 0.185170),
    (4, "zhang2000"): (831.806, 831.822, 304.527, 206.788, 0.28666, -0.229485, 0.195319, None,
                       None, 0.313670, 0.178635),
    (4, "mao2004"): (833.020, 832.934, 304.525, 208.332, None, -0.229563, 0.184510, 0.0010256,
                     0.0001626, 0.313664, 0.175119),
    (5, "zhang2000"): (832.500, 832.53, 303.959, 206.585, 0.204513, -0.228601, 0.190335, None,
                       None, 0.289319, 0.171771),
    (5, "mao2004"): (832.957, 832.895, 304.146, 208.605, None, -0.228697, 0.179280, 0.0010489,
                     0.0001103, 0.288859, 0.168352),
}


@pytest.mark.parametrize("n_views,model", list(TABLE))
def test_reproduces_table(zhang_data, n_views, model):
    X, U = zhang_data
    res = calibrate_camera([X] * n_views, U[:n_views], (640, 480), model=model, flat_board=True)
    fx, fy, cx, cy, g, k1, k2, p1, p2, s_mean, s_std = TABLE[(n_views, model)]
    c = res.camera
    # the table prints 832.53 for fy (two decimals): allow its rounding
    tol_f = 0.005 if (n_views, model) != (5, "zhang2000") else 0.0051
    assert abs(c.fx - fx) < tol_f
    assert abs(c.fy - fy) < tol_f
    assert abs(c.cx - cx) < 0.005
    assert abs(c.cy - cy) < 0.005
    assert abs(c.dist[0] - k1) < 1e-5
    assert abs(c.dist[1] - k2) < (5e-5 if model == "zhang2000" else 1e-5)
    if model == "mao2004":
        assert c.skew == 0.0
        assert abs(c.dist[2] - p1) < 2e-7
        assert abs(c.dist[3] - p2) < 2e-7
    else:
        assert abs(c.skew - g) < 1e-4
        assert np.all(c.dist[2:] == 0.0)
    assert abs(res.mean_error - s_mean) < 5e-5
    assert abs(res.std_error - s_std) < 5e-5
    # the paper's method leaves no mean residual (Table 2 prints -0.000000)
    if model == "mao2004":
        assert np.all(np.abs(res.mean_residual) < 5e-6)


def test_mao_beats_zhang_on_every_column(zhang_data):
    """The paper's claim, Table 2: the two-stage model fits better in every column."""
    X, U = zhang_data
    for n in (2, 3, 4, 5):
        mao = calibrate_camera([X] * n, U[:n], (640, 480), model="mao2004", flat_board=True)
        zh = calibrate_camera([X] * n, U[:n], (640, 480), model="zhang2000", flat_board=True)
        assert mao.mean_error < zh.mean_error + 3e-5
        assert mao.std_error < zh.std_error


def test_opencv_reaches_the_same_optimum(zhang_data):
    """OpenCV's calibrateCamera with k3 fixed is an independent oracle for mao2004."""
    cv2 = pytest.importorskip("cv2")
    X, U = zhang_data
    res = calibrate_camera([X] * 5, U, (640, 480), model="mao2004", flat_board=True)
    obj = [X.astype(np.float32)] * 5
    img = [u.astype(np.float32) for u in U]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    rms, K, d, *_ = cv2.calibrateCamera(obj, img, (640, 480), None, None,
                                        flags=cv2.CALIB_FIX_K3, criteria=crit)
    assert abs(rms - res.rms) < 1e-4
    np.testing.assert_allclose(res.camera.K, K, atol=0.01)
    np.testing.assert_allclose(res.camera.dist, d.ravel()[:4], atol=2e-5)
