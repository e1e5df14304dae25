"""Joint trajectories within velocity and acceleration limits (synchronized quintic)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JointTrajectory", "plan_quintic"]

# Peak |s'| and |s''| of s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1].
_PEAK_V = 15.0 / 8.0
_PEAK_A = 10.0 / np.sqrt(3.0)


@dataclass
class JointTrajectory:
    """A sampled joint trajectory.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times (s), ``t[0] = 0``, step ``dt``.
    q, qd, qdd : ndarray, shape (K, 6)
        Position (rad), velocity (rad/s) and acceleration (rad/s²).
    duration : float
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    duration: float


def plan_quintic(q0, q1, v_max, a_max, dt: float, margin: float = 0.9) -> JointTrajectory:
    """Rest-to-rest quintic from ``q0`` to ``q1``, all joints synchronized.

    The duration is the smallest multiple of ``dt`` for which every joint stays within
    ``margin`` times its velocity and acceleration limit.

    Parameters
    ----------
    q0, q1 : array_like, shape (6,)
        Start and goal joints (rad).
    v_max, a_max : array_like, shape (6,)
        Joint velocity (rad/s) and acceleration (rad/s²) limits.
    dt : float
        Sample period (s).
    margin : float
        Fraction of the limits to plan for, in (0, 1].

    Returns
    -------
    JointTrajectory
    """
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    v_max, a_max = np.asarray(v_max, float), np.asarray(a_max, float)
    if not (q0.shape == q1.shape == v_max.shape == a_max.shape == (6,)):
        raise ValueError("q0, q1, v_max and a_max must all have shape (6,)")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
        raise ValueError("q0 and q1 must be finite")
    if np.any(v_max <= 0) or np.any(a_max <= 0):
        raise ValueError("v_max and a_max must be positive")
    if not 0 < margin <= 1 or dt <= 0:
        raise ValueError("margin must be in (0, 1] and dt positive")
    dq = q1 - q0
    T = max(np.max(_PEAK_V * np.abs(dq) / (margin * v_max)),
            np.max(np.sqrt(_PEAK_A * np.abs(dq) / (margin * a_max))), dt)
    K = int(np.ceil(T / dt - 1e-9))
    T = K * dt
    t = np.arange(K + 1) * dt
    tau = t / T
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sd = 30 * tau**2 * (1 - tau) ** 2 / T
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
    q = q0 + s[:, None] * dq
    q[-1] = q1
    return JointTrajectory(t, q, sd[:, None] * dq, sdd[:, None] * dq, T)
