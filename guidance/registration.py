"""Rig-to-robot registration (hand–eye with a marker on the flange).

The robot carries a marker at an unknown offset ``m`` (flange frame) and visits M ≥ 6
configurations ``q_i``; the rig triangulates the marker at ``p_i`` (camera frame). Then

    T_base_flange(q_i) @ m = T_base_cam @ p_i            for every i,

i.e. ``R p_i + t − R_i m = t_i`` with ``(R_i, t_i)`` the flange pose from FK. This is linear
in ``(R, t, m)`` once ``R`` is relaxed to any 3×3 matrix: that solution, projected onto
SO(3) (or, for coplanar visits, an alternation of Kabsch/Umeyama and linear least squares
for ``m`` starting at ``m = 0``), starts a nonlinear least-squares refinement over
(rotation vector, t, m). The 1σ uncertainties come from the Gauss–Newton covariance
``s² (JᵀJ)⁻¹`` with ``s² = SSR / (3M − 9)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from guidance.errors import DegenerateVisits

__all__ = ["RegistrationResult", "register_rig_to_base", "registration_covariance"]


@dataclass
class RegistrationResult:
    """Result of :func:`register_rig_to_base`.

    Attributes
    ----------
    T_base_cam : ndarray, shape (4, 4)
        Maps camera coordinates to base coordinates (``X_base = T_base_cam @ X_cam``).
    marker_flange : ndarray, shape (3,)
        Marker offset in the flange frame (m).
    residuals : ndarray, shape (M, 3)
        ``T_base_cam @ p_cam_i − T_base_flange(q_i) @ m`` (m), base frame.
    rms : float
        RMS of the residual vectors' norms (m).
    max_residual : float
        Largest residual norm (m).
    sigma_rotation : ndarray, shape (3,)
        1σ of the rotation of ``T_base_cam`` (rad, small rotation about base axes).
    sigma_translation, sigma_marker : ndarray, shape (3,)
        1σ of the translation of ``T_base_cam`` and of the marker offset (m).
    covariance : ndarray, shape (9, 9)
        Covariance of (rotation, translation, marker).
    n_visits : int
    nfev : int
    success : bool
    message : str
    """

    T_base_cam: np.ndarray
    marker_flange: np.ndarray
    residuals: np.ndarray
    rms: float
    max_residual: float
    sigma_rotation: np.ndarray
    sigma_translation: np.ndarray
    sigma_marker: np.ndarray
    covariance: np.ndarray
    n_visits: int
    nfev: int
    success: bool
    message: str

    def to_config(self) -> dict:
        """``{"T_base_cam": 4×4 nested list, "marker_flange": [x, y, z]}``."""
        return {"T_base_cam": self.T_base_cam.tolist(),
                "marker_flange": self.marker_flange.tolist()}


def _kabsch(P: np.ndarray, Q: np.ndarray):
    """R, t minimizing sum |R P_i + t − Q_i|² (P, Q: (M, 3))."""
    pc, qc = P.mean(0), Q.mean(0)
    H = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ S @ U.T
    return R, qc - R @ pc


def _project_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0.0]])


def register_rig_to_base(p_cam, q, robot=None, *, min_visits: int = 6,
                         collinear_tol: float = 1e-3) -> RegistrationResult:
    """Solve ``T_base_cam`` and the flange marker offset from M visits.

    Parameters
    ----------
    p_cam : array_like, shape (M, 3)
        Triangulated marker positions in the camera frame (m).
    q : array_like, shape (M, 6)
        Joint vectors of the visits (rad).
    robot : Puma560, optional
        Gives the flange poses by FK (the tool frame is not used).
    min_visits : int
        Fewest visits accepted (at least 6).
    collinear_tol : float
        Ratio of the second to the first singular value of the centred points below which
        the visits count as collinear.

    Returns
    -------
    RegistrationResult

    Raises
    ------
    DegenerateVisits
        Too few visits, collinear marker positions, or flange orientations that do not
        vary (the marker offset is then not separable from the translation).
    """
    p_cam, q = _checked_visits(p_cam, q, min_visits, collinear_tol)
    M = len(p_cam)
    Rf, tf = _flange_poses(robot, q)
    x0 = _initial_estimate(p_cam, Rf, tf)

    def resid(x):
        Rx = Rotation.from_rotvec(x[:3]).as_matrix()
        return (p_cam @ Rx.T + x[3:6] - np.einsum("nij,j->ni", Rf, x[6:9]) - tf).reshape(-1)

    sol = least_squares(resid, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    R = Rotation.from_rotvec(sol.x[:3]).as_matrix()
    t, m = sol.x[3:6], sol.x[6:9]
    res = resid(sol.x).reshape(M, 3)
    cov = _covariance(p_cam @ R.T, Rf, res)
    sig = np.sqrt(np.diag(cov))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    norms = np.linalg.norm(res, axis=1)
    return RegistrationResult(
        T_base_cam=T, marker_flange=m, residuals=res, rms=float(np.sqrt(np.mean(norms**2))),
        max_residual=float(norms.max()), sigma_rotation=sig[:3], sigma_translation=sig[3:6],
        sigma_marker=sig[6:9], covariance=cov, n_visits=M, nfev=int(sol.nfev),
        success=bool(sol.success), message=str(sol.message))


def registration_covariance(T_base_cam, marker_flange, q, residuals, robot=None
                            ) -> np.ndarray:
    """The covariance (9, 9) of :func:`register_rig_to_base`'s solution from what it
    returned: the rotation (rad, left perturbation), translation (m) and marker (m).

    The camera points need not be kept: the residual ``r_i = R p_i + t − R_i m − t_i``
    gives ``R p_i = r_i + R_i m + t_i − t`` back, and with it the Jacobian.

    Parameters
    ----------
    T_base_cam : array_like, shape (4, 4)
    marker_flange : array_like, shape (3,)
    q : array_like, shape (M, 6)
        The visits' joints (rad).
    residuals : array_like, shape (M, 3)
        ``RegistrationResult.residuals`` (m).
    robot : Puma560, optional
        Gives the flange poses by FK.
    """
    T = np.asarray(T_base_cam, dtype=float)
    res = np.asarray(residuals, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 6 or res.shape != (len(q), 3) or len(q) < 4:
        raise ValueError(f"q (M, 6) and residuals (M, 3) with M > 3 visits, got {q.shape} "
                         f"and {res.shape}")
    Rf, tf = _flange_poses(robot, q)
    Rp = res + np.einsum("nij,j->ni", Rf, np.asarray(marker_flange, dtype=float)) + tf \
        - T[:3, 3]
    return _covariance(Rp, Rf, res)


def _checked_visits(p_cam, q, min_visits: int, collinear_tol: float):
    """``p_cam`` (M, 3) and ``q`` (M, 6) as float arrays, or the reason they cannot register."""
    p_cam = np.asarray(p_cam, dtype=float)
    q = np.asarray(q, dtype=float)
    if p_cam.ndim != 2 or p_cam.shape[1] != 3:
        raise ValueError(f"p_cam must have shape (M, 3), got {p_cam.shape}")
    if q.ndim != 2 or q.shape[1] != 6 or q.shape[0] != p_cam.shape[0]:
        raise ValueError(f"q must have shape (M, 6) with M = {p_cam.shape[0]} rows like "
                         f"p_cam, got {q.shape}")
    if not (np.all(np.isfinite(p_cam)) and np.all(np.isfinite(q))):
        raise ValueError("p_cam and q must be finite: drop the visits where triangulation "
                         "failed")
    M = p_cam.shape[0]
    min_visits = max(int(min_visits), 6)
    if M < min_visits:
        raise DegenerateVisits(f"{M} visits given; at least {min_visits} are needed (visit "
                               "well-spread configurations)")
    s = np.linalg.svd(p_cam - p_cam.mean(0), compute_uv=False)
    if s[0] < 1e-6 or s[1] < collinear_tol * s[0]:
        raise DegenerateVisits("the marker positions are (nearly) collinear: visit "
                               "configurations spread in at least two directions")
    return p_cam, q


def _flange_poses(robot, q: np.ndarray):
    """Rotations (M, 3, 3) and origins (M, 3) of ``T_base_flange`` at the visits, checked to
    vary in orientation (else the marker offset is not separable from the translation)."""
    if robot is None:
        from guidance.robot import Puma560

        robot = Puma560(safe_workspace=None)
    Tf = robot.fk_batch(q, frame="flange")
    Rf, tf = Tf[:, :3, :3], Tf[:, :3, 3]
    ang = np.linalg.norm(Rotation.from_matrix(np.einsum("ji,njk->nik", Rf[0], Rf)).as_rotvec(),
                         axis=1)
    if ang.max() < 1e-2:
        raise DegenerateVisits("the flange orientation hardly varies between visits: the "
                               "marker offset cannot be told from the translation; rotate "
                               "the wrist between visits")
    return Rf, tf


def _initial_estimate(p_cam: np.ndarray, Rf: np.ndarray, tf: np.ndarray) -> np.ndarray:
    """Start ``(rotvec of R_base_cam, t_base_cam, m_flange)`` (9,) of the least squares."""
    M = len(p_cam)
    # Linear start with R relaxed: [kron(I, p_i^T), I, -R_i] x = t_i.
    A = np.zeros((3 * M, 15))
    for r in range(3):
        A[r::3, 3 * r:3 * r + 3] = p_cam
        A[r::3, 9 + r] = 1.0
    A[:, 12:] = -Rf.reshape(3 * M, 3)
    b = tf.reshape(-1)
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] > 1e-9 * sv[0]:
        x = np.linalg.lstsq(A, b, rcond=None)[0]
        R = _project_so3(x[:9].reshape(3, 3))
    else:  # coplanar visits: alternate Kabsch and the marker offset from m = 0
        m = np.zeros(3)
        for _ in range(50):
            R, t = _kabsch(p_cam, np.einsum("nij,j->ni", Rf, m) + tf)
            m_new = np.linalg.lstsq(Rf.reshape(3 * M, 3),
                                    (p_cam @ R.T + t - tf).reshape(-1), rcond=None)[0]
            if np.linalg.norm(m_new - m) < 1e-12:
                break
            m = m_new
    # t and m given R (linear).
    B = np.hstack([np.tile(np.eye(3), (M, 1)), -Rf.reshape(3 * M, 3)])
    tm = np.linalg.lstsq(B, (tf - p_cam @ R.T).reshape(-1), rcond=None)[0]
    return np.concatenate([Rotation.from_matrix(R).as_rotvec(), tm])


def _covariance(Rp: np.ndarray, Rf: np.ndarray, res: np.ndarray) -> np.ndarray:
    """σ²(JᵀJ)⁻¹ (9, 9) in (left rotation perturbation, t, m), σ² = Σr²/(3M − 9).

    ``Rp`` (M, 3) are the camera points rotated into the base frame, ``Rf`` (M, 3, 3) the
    flange rotations, ``res`` (M, 3) the residuals at the optimum.
    """
    M = len(Rp)
    J = np.zeros((3 * M, 9))
    for i in range(M):
        J[3 * i:3 * i + 3, :3] = -_skew(Rp[i])
        J[3 * i:3 * i + 3, 3:6] = np.eye(3)
        J[3 * i:3 * i + 3, 6:9] = -Rf[i]
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e14:
        raise DegenerateVisits("the visits do not determine the registration (singular "
                               "normal equations): spread the configurations")
    s2 = float(res.reshape(-1) @ res.reshape(-1)) / (3 * M - 9)
    return s2 * np.linalg.inv(JtJ)
