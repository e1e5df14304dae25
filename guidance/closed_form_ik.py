"""The Puma560's closed-form inverse kinematics (Paul & Zhang, 1986) and its branches.

The wrist centre fixes θ1–θ3 (shoulder × elbow branches), the flange orientation θ4–θ6 (the
wrist flip): 8 branches, vectorized over goals. ``θ5 ≈ 0`` (the wrist singularity) leaves only
``θ4 + θ6`` determined; ``θ4`` is taken from the reference joints. Angles in radians, lengths
in metres, DH parameters from :mod:`guidance.dh`. :class:`guidance.robot.Puma560` checks every
branch by forward kinematics and polishes it.
"""

from __future__ import annotations

import math

import numpy as np

from guidance.dh import Q_MAX, Q_MIN, A, D

__all__ = ["closed_form_ik", "closed_form_one", "branch_signs", "branch_name", "rotation_angle",
           "wrap_nearest", "wrist_workspace_distance"]

_TWO_PI = 2.0 * np.pi
# Arm geometry of the closed form.
_D1, _A2, _D3 = D[0], A[1], D[2]
_L3 = float(np.hypot(A[2], D[3]))  # elbow to wrist centre
_PHI = float(np.arctan2(D[3], A[2]))  # angle of that segment to DH x3
_R_OUT = float(np.hypot(_D3, _A2 + _L3))  # wrist-centre shell about the shoulder point
_R_IN = float(np.hypot(_D3, _A2 - _L3))
# Branch signs, ordered shoulder × elbow × wrist (8 rows).
_BRANCHES = np.array([(s, e, w) for s in (1, -1) for e in (1, -1) for w in (1, -1)])


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``Ra^T Rb`` for stacks (..., 3, 3), accurate at small angles.

    Uses ``||Ra - Rb||_F = 2 sqrt(2) sin(θ / 2)``.
    """
    f = np.sqrt(np.sum((Ra - Rb) ** 2, axis=(-2, -1))) / (2.0 * np.sqrt(2.0))
    return 2.0 * np.arcsin(np.minimum(f, 1.0))


def wrist_workspace_distance(p_wrist: np.ndarray) -> np.ndarray:
    """Distance (m) of wrist-centre points to the wrist workspace of the arm.

    The wrist centre of the Puma560 (joint limits ignored) reaches the spherical shell
    ``R_in <= |p - shoulder| <= R_out`` about the shoulder point ``(0, 0, d1)`` outside the
    cylinder ``r_xy < d3``. The distance is computed exactly in the meridian half-plane.

    Parameters
    ----------
    p_wrist : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (...)
    """
    p = np.asarray(p_wrist, dtype=float)
    r = np.hypot(p[..., 0], p[..., 1])
    h = p[..., 2] - _D1
    rho = np.hypot(r, h)
    in_shell = (rho >= _R_IN) & (rho <= _R_OUT)
    inside = in_shell & (r >= _D3)
    cands = []
    # Radial projections onto the two spheres (valid where they land at r >= d3).
    for R in (_R_OUT, _R_IN):
        scale = R / np.maximum(rho, 1e-300)
        ok = r * scale >= _D3
        cands.append(np.where(ok, np.abs(rho - R), np.inf))
    # Projection onto the cylinder r = d3 (valid where h lies on the shell there).
    hmin, hmax = np.sqrt(max(_R_IN**2 - _D3**2, 0.0)), np.sqrt(_R_OUT**2 - _D3**2)
    ok = (np.abs(h) >= hmin) & (np.abs(h) <= hmax)
    cands.append(np.where(ok, np.abs(r - _D3), np.inf))
    # The four corners.
    for hc in (hmin, -hmin, hmax, -hmax):
        cands.append(np.hypot(r - _D3, h - hc))
    dist = np.min(np.stack(cands, 0), 0)
    return np.where(inside, 0.0, dist)


def wrap_nearest(Q: np.ndarray, q_ref: np.ndarray, tol: float = 1e-9):
    """Shift each angle by a multiple of 2π into the limits, nearest to ``q_ref``.

    The representative nearest to ``q_ref`` is taken when it lies within the limits, else
    the one a turn further inside (every joint range spans less than 4π).

    Returns the wrapped angles (..., 6) and a validity mask (...).
    """
    lo, hi = Q_MIN - tol, Q_MAX + tol
    c = Q + _TWO_PI * np.round((q_ref - Q) / _TWO_PI)
    c = np.where(c > hi, c - _TWO_PI, np.where(c < lo, c + _TWO_PI, c))
    ok = ((c >= lo) & (c <= hi)).all(-1)
    return np.clip(c, Q_MIN, Q_MAX), ok


def closed_form_ik(T_flange: np.ndarray, q_ref: np.ndarray, sing_tol: float = 1e-10):
    """Closed-form (Paul & Zhang) IK of the flange pose, all 8 branches, vectorized.

    Parameters
    ----------
    T_flange : ndarray, shape (N, 4, 4)
        Goal ``T_base_flange``.
    q_ref : ndarray, shape (N, 6)
        Reference joints: θ4 at the wrist singularity (θ5 = 0) is taken from it.
    sing_tol : float
        ``|sin θ5|`` below which the wrist is treated as singular.

    Returns
    -------
    Q : ndarray, shape (N, 8, 6)
        Candidate joint vectors (not wrapped into the limits, not checked).
    reachable : ndarray of bool, shape (N,)
        Whether the wrist centre lies in the arm's workspace.
    """
    N = T_flange.shape[0]
    R06 = T_flange[:, :3, :3]
    pw = T_flange[:, :3, 3] - D[5] * R06[:, :, 2]
    px, py, pz = pw[:, 0], pw[:, 1], pw[:, 2]
    x2 = px * px + py * py - _D3 * _D3
    y = pz - _D1
    cosb = (x2 + y * y - _A2 * _A2 - _L3 * _L3) / (2.0 * _A2 * _L3)
    reachable = (x2 > -1e-10) & (np.abs(cosb) <= 1.0 + 1e-10)
    # Shoulder singularity: wrist centre on the cylinder r_xy = d3 -> x = 0, one q1.
    xa = np.sqrt(np.maximum(x2, 0.0))
    S, E, W = _BRANCHES[:, 0], _BRANCHES[:, 1], _BRANCHES[:, 2]
    x = S[None, :] * xa[:, None]  # (N, 8)
    q1 = np.arctan2(py, px)[:, None] + np.arctan2(_D3, x)
    beta = E[None, :] * np.arccos(np.clip(cosb, -1.0, 1.0))[:, None]  # q3 + phi
    q3 = beta - _PHI
    q2 = np.arctan2(y[:, None], x) - np.arctan2(_L3 * np.sin(beta), _A2 + _L3 * np.cos(beta))
    Q = np.zeros((N, 8, 6))
    Q[..., 0], Q[..., 1], Q[..., 2] = q1, q2, q3
    # R03 = Rz(q1) Rx(90°) Rz(q2 + q3) Rx(-90°) = Rz(q1) Ry(-(q2 + q3)), so
    # R36 = R03^T R06 = Ry(q23) Rz(-q1) R06.
    c1, s1 = np.cos(q1), np.sin(q1)
    q23 = q2 + q3
    c23, s23 = np.cos(q23), np.sin(q23)
    r = R06[:, None]  # (N, 1, 3, 3)
    # M = Rz(-q1) R06
    m0 = c1[..., None] * r[..., 0, :] + s1[..., None] * r[..., 1, :]
    m1 = -s1[..., None] * r[..., 0, :] + c1[..., None] * r[..., 1, :]
    m2 = np.broadcast_to(r[..., 2, :], m0.shape)
    # R36 = Ry(q23) M
    R36 = np.empty(m0.shape[:-1] + (3, 3))
    R36[..., 0, :] = c23[..., None] * m0 + s23[..., None] * m2
    R36[..., 1, :] = m1
    R36[..., 2, :] = -s23[..., None] * m0 + c23[..., None] * m2
    # R36 = Rz(q4) Ry(-q5) Rz(q6).
    c5 = R36[..., 2, 2]
    s5a = np.hypot(R36[..., 0, 2], R36[..., 1, 2])
    Wn = W[None, :]
    q5 = np.arctan2(Wn * s5a, c5)
    q4 = np.arctan2(-Wn * R36[..., 1, 2], -Wn * R36[..., 0, 2])
    q6 = np.arctan2(-Wn * R36[..., 2, 1], Wn * R36[..., 2, 0])
    sing = s5a < sing_tol
    if np.any(sing):
        q4r = np.broadcast_to(q_ref[:, None, 3], q4.shape)
        up = c5 > 0  # q5 = 0: R36 = Rz(q4 + q6); q5 = pi: R36 = Rz(q4 - q6) diag(-1, 1, -1)
        s46 = np.where(up, np.arctan2(R36[..., 1, 0], R36[..., 0, 0]),
                       np.arctan2(-R36[..., 1, 0], -R36[..., 0, 0]))
        q4 = np.where(sing, q4r, q4)
        q6 = np.where(sing, np.where(up, s46 - q4r, q4r - s46), q6)
        q5 = np.where(sing, np.where(up, 0.0, np.pi), q5)
    Q[..., 3], Q[..., 4], Q[..., 5] = q4, q5, q6
    return Q, reachable


def closed_form_one(Tf: np.ndarray, q4_ref: float, sing_tol: float = 1e-10):
    """Scalar closed form of one flange pose: (8, 6) candidates, or None if out of reach.

    Same equations and branch order as :func:`closed_form_ik` (faster for one goal).
    """
    R = Tf[:3, :3].tolist()
    p = Tf[:3, 3].tolist()
    px, py, pz = (p[0] - D[5] * R[0][2], p[1] - D[5] * R[1][2], p[2] - D[5] * R[2][2])
    x2 = px * px + py * py - _D3 * _D3
    y = pz - _D1
    cosb = (x2 + y * y - _A2 * _A2 - _L3 * _L3) / (2.0 * _A2 * _L3)
    if x2 <= -1e-10 or abs(cosb) > 1.0 + 1e-10:
        return None
    xa = math.sqrt(max(x2, 0.0))
    acb = math.acos(min(max(cosb, -1.0), 1.0))
    atp = math.atan2(py, px)
    R0, R1, R2 = R
    out = []
    for s in (1.0, -1.0):
        x = s * xa
        q1 = atp + math.atan2(_D3, x)
        c1, s1 = math.cos(q1), math.sin(q1)
        m0 = [c1 * R0[j] + s1 * R1[j] for j in range(3)]
        m1 = [-s1 * R0[j] + c1 * R1[j] for j in range(3)]
        aty = math.atan2(y, x)
        for e in (1.0, -1.0):
            beta = e * acb
            q3 = beta - _PHI
            q2 = aty - math.atan2(_L3 * math.sin(beta), _A2 + _L3 * math.cos(beta))
            q23 = q2 + q3
            c23, s23 = math.cos(q23), math.sin(q23)
            r00 = c23 * m0[0] + s23 * R2[0]
            r02 = c23 * m0[2] + s23 * R2[2]
            r10, r12 = m1[0], m1[2]
            r20 = -s23 * m0[0] + c23 * R2[0]
            r21 = -s23 * m0[1] + c23 * R2[1]
            r22 = -s23 * m0[2] + c23 * R2[2]
            s5a = math.hypot(r02, r12)
            for w in (1.0, -1.0):
                if s5a < sing_tol:
                    if r22 > 0:
                        q4, q5 = q4_ref, 0.0
                        q6 = math.atan2(r10, r00) - q4
                    else:
                        q4, q5 = q4_ref, math.pi
                        q6 = q4 - math.atan2(-r10, -r00)
                else:
                    q5 = math.atan2(w * s5a, r22)
                    q4 = math.atan2(-w * r12, -w * r02)
                    q6 = math.atan2(-w * r21, w * r20)
                out.append((q1, q2, q3, q4, q5, q6))
    return np.array(out)


def branch_signs(q: np.ndarray) -> np.ndarray:
    """(shoulder, elbow, wrist) signs of joint vectors (..., 6), computed from the angles."""
    q = np.asarray(q, dtype=float)
    q2, q3, q5 = q[..., 1], q[..., 2], q[..., 4]
    x = _A2 * np.cos(q2) + _L3 * np.cos(q2 + q3 + _PHI)
    s = np.where(x >= 0, 1, -1)
    e = np.where(np.sin(q3 + _PHI) >= 0, 1, -1)
    w = np.where(np.sin(q5) >= 0, 1, -1)
    return np.stack([s, e, w], -1)


def branch_name(signs) -> str:
    """``front|back-up|down-flip|noflip`` of (shoulder, elbow, wrist) signs (3,)."""
    s, e, w = (int(v) for v in signs)
    return f"{'front' if s > 0 else 'back'}-{'up' if e * s < 0 else 'down'}-" + (
        "noflip" if w > 0 else "flip"
    )
