"""The Puma560 kinematic table (standard Denavit–Hartenberg) and a vectorized DH product.

The numbers are those of Corke's Robotics Toolbox model (Corke & Armstrong-Hélouvry 1994),
with the pedestal included in ``d1``. Link ``i`` moves with joint ``i``; the standard DH
transform of link ``i`` is ``Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "A",
    "ALPHA",
    "D",
    "LINK_MASSES",
    "LINK_COMS",
    "LINK_INERTIAS",
    "NAMED_POSES",
    "OFFSETS",
    "Q_MAX",
    "Q_MIN",
    "dh_fk",
]

#: Link offsets d_i (m), pedestal included in d1.
D = np.array([0.67183, 0.0, 0.15005, 0.4318, 0.0, 0.0])
#: Link lengths a_i (m).
A = np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0])
#: Link twists α_i (rad).
ALPHA = np.deg2rad([90.0, 0.0, -90.0, 90.0, -90.0, 0.0])
#: Joint offsets (rad): zero for this model.
OFFSETS = np.zeros(6)
#: Joint limits (rad).
Q_MIN = np.deg2rad([-160.0, -45.0, -225.0, -110.0, -100.0, -266.0])
Q_MAX = np.deg2rad([160.0, 225.0, 45.0, 170.0, 100.0, 266.0])

#: Named poses (rad): zero, ready (arm up), straight (elbow straight out), nominal.
NAMED_POSES = {
    "qz": np.zeros(6),
    "qr": np.deg2rad([0.0, 90.0, -90.0, 0.0, 0.0, 0.0]),
    "qs": np.deg2rad([0.0, 0.0, -90.0, 0.0, 0.0, 0.0]),
    "qn": np.deg2rad([0.0, 45.0, -180.0, 0.0, 45.0, 0.0]),
}

# Dynamics of Corke's model, expressed in the DH frame of each link. Link 1 has no mass in
# that model (its rotor inertia only); a small positive mass keeps simulators happy.
LINK_MASSES = np.array([1e-3, 17.4, 4.8, 0.82, 0.34, 0.09])
LINK_COMS = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.3638, 0.006, 0.2275],
        [-0.0203, -0.0141, 0.070],
        [0.0, 0.019, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.032],
    ]
)
#: Principal moments (Ixx, Iyy, Izz) in kg m², about the centre of mass, DH link axes.
LINK_INERTIAS = np.array(
    [
        [1e-6, 0.35, 1e-6],
        [0.13, 0.524, 0.539],
        [0.066, 0.086, 0.0125],
        [1.8e-3, 1.3e-3, 1.8e-3],
        [0.3e-3, 0.4e-3, 0.3e-3],
        [0.15e-3, 0.15e-3, 0.04e-3],
    ]
)


def dh_link_transforms(q: np.ndarray) -> np.ndarray:
    """Standard DH link transforms for a batch of joint vectors.

    Parameters
    ----------
    q : ndarray, shape (..., 6)
        Joint angles (rad).

    Returns
    -------
    ndarray, shape (..., 6, 4, 4)
        ``T_{i-1,i}`` for i = 1..6.
    """
    th = np.asarray(q, dtype=float) + OFFSETS
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(ALPHA), np.sin(ALPHA)
    T = np.zeros(th.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = A * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = A * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = D
    T[..., 3, 3] = 1.0
    return T


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Base-to-flange transform by the DH product, vectorized over a batch.

    Parameters
    ----------
    q : ndarray, shape (..., 6)
        Joint angles (rad).

    Returns
    -------
    ndarray, shape (..., 4, 4)
        ``T_base_flange``.
    """
    L = dh_link_transforms(q)
    T = L[..., 0, :, :]
    for i in range(1, 6):
        T = T @ L[..., i, :, :]
    return T
