"""Independent truth for the guidance tests: the Puma560 DH product written from the issue."""

import numpy as np

# The DH table of the issue, written independently of guidance.dh.
D = [0.67183, 0.0, 0.15005, 0.4318, 0.0, 0.0]
A = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
ALPHA = [np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]
LO = np.radians([-160, -45, -225, -110, -100, -266])
HI = np.radians([160, 225, 45, 170, 100, 266])


def dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def fk_dh(q):
    T = np.eye(4)
    for i in range(6):
        T = T @ dh(q[i], D[i], A[i], ALPHA[i])
    return T


def jac_dh(q):
    """Geometric Jacobian [v; w] of the flange origin, base frame, from the DH frames."""
    frames = [np.eye(4)]
    for i in range(6):
        frames.append(frames[-1] @ dh(q[i], D[i], A[i], ALPHA[i]))
    p = frames[-1][:3, 3]
    J = np.zeros((6, 6))
    for i in range(6):
        z, o = frames[i][:3, 2], frames[i][:3, 3]
        J[:3, i] = np.cross(z, p - o)
        J[3:, i] = z
    return J


#: A joint goal well inside the limits, used by the CAN tests.
Q_GOAL = np.array([0.5, 0.4, -1.2, 0.6, 0.3, 1.0])


def target_of(q):
    """Flange position of ``q`` by the DH product (the independent truth)."""
    return fk_dh(q)[:3, 3]
