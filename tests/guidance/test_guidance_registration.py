"""Rig-to-robot registration against synthetic ground truth."""

import numpy as np
import pytest
from dh_truth import HI, LO, fk_dh
from scipy.spatial.transform import Rotation

from guidance import DegenerateVisits, Puma560, register_rig_to_base

TRUE_T = np.eye(4)
TRUE_T[:3, :3] = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
TRUE_T[:3, 3] = (1.4, -0.6, 0.9)
TRUE_M = np.array([0.02, -0.015, 0.06])


def visits(rng, M, sigma=0.0):
    Q = rng.uniform(LO, HI, (M, 6))
    p_base = np.array([(fk_dh(q) @ np.append(TRUE_M, 1.0))[:3] for q in Q])
    T_cam_base = np.linalg.inv(TRUE_T)
    p_cam = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    return p_cam + rng.normal(0, sigma, p_cam.shape), Q


@pytest.fixture(scope="module")
def robot():
    return Puma560(safe_workspace=None)


def test_noise_free_visits_recover_the_truth(robot):
    p, Q = visits(np.random.default_rng(20), 8)
    r = register_rig_to_base(p, Q, robot)
    assert np.abs(r.T_base_cam - TRUE_T).max() < 1e-9
    assert np.abs(r.marker_flange - TRUE_M).max() < 1e-9
    assert r.rms < 1e-10 and r.residuals.shape == (8, 3) and r.success


def test_noisy_visits_within_reported_sigma(robot):
    rng = np.random.default_rng(21)
    sigma = 0.5e-3
    errs, sigs = [], []
    for _ in range(40):
        p, Q = visits(rng, 12, sigma)
        r = register_rig_to_base(p, Q, robot)
        errs.append(np.concatenate([r.T_base_cam[:3, 3] - TRUE_T[:3, 3],
                                    r.marker_flange - TRUE_M]))
        sigs.append(np.concatenate([r.sigma_translation, r.sigma_marker]))
        # Residual RMS is the noise level (3 components, 9 of 36 dof used).
        assert 0.4 * sigma * np.sqrt(3) < r.rms < 1.6 * sigma * np.sqrt(3)
    errs, sigs = np.array(errs), np.array(sigs)
    # Reported 1σ against the empirical spread over 40 trials.
    ratio = errs.std(0) / sigs.mean(0)
    assert np.all(ratio > 0.6) and np.all(ratio < 1.6), ratio
    assert np.abs(errs).max() < 5e-3


def test_coplanar_visits_use_the_alternating_start(robot):
    # Visits whose marker positions lie on a plane (all at the same height).
    rng = np.random.default_rng(22)
    Q = []
    while len(Q) < 8:
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = (rng.uniform(0.3, 0.6), rng.uniform(-0.4, 0.4), 0.8)
        T[:3, 3] -= T[:3, :3] @ TRUE_M  # marker at that point
        try:
            Q.append(robot.ik(T).q)
        except Exception:
            continue
    Q = np.array(Q)
    p_base = np.array([(fk_dh(q) @ np.append(TRUE_M, 1.0))[:3] for q in Q])
    assert np.ptp(p_base[:, 2]) < 1e-9
    T_cam_base = np.linalg.inv(TRUE_T)
    p = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    r = register_rig_to_base(p, Q, robot)
    assert np.abs(r.T_base_cam - TRUE_T).max() < 1e-8
    assert np.abs(r.marker_flange - TRUE_M).max() < 1e-8


def test_degenerate_visit_sets_are_rejected(robot):
    rng = np.random.default_rng(23)
    p, Q = visits(rng, 8)
    with pytest.raises(DegenerateVisits, match="at least 6"):
        register_rig_to_base(p[:5], Q[:5], robot)
    line = np.outer(np.linspace(0, 1, 8), [0.1, 0.2, 0.3]) + (0.5, 0, 1)
    with pytest.raises(DegenerateVisits, match="collinear"):
        register_rig_to_base(line, Q, robot)
    # Constant flange orientation: the offset is not separable from the translation.
    R = Rotation.from_rotvec([0.0, 2.5, 0.0]).as_matrix()
    Qc = []
    for x, y, z in rng.uniform((0.3, -0.3, 0.5), (0.6, 0.3, 0.9), (8, 3)):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, (x, y, z)
        Qc.append(robot.ik(T).q)
    Qc = np.array(Qc)
    pc = np.array([(fk_dh(q) @ np.append(TRUE_M, 1.0))[:3] for q in Qc])
    with pytest.raises(DegenerateVisits, match="orientation"):
        register_rig_to_base(pc, Qc, robot)
    with pytest.raises(ValueError, match="finite"):
        p2 = p.copy()
        p2[0, 0] = np.nan
        register_rig_to_base(p2, Q, robot)
