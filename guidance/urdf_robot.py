"""A robot read from its URDF by Pinocchio: the model, the URDF's joint tree, link placements.

What a drawing of the arm needs (:mod:`rig.viz.recording`) without reading the URDF a second
time: the path of the URDF (its geometry), which link hangs on which through which joint,
and where every link is at given joint values. The tree is the one Pinocchio built: every
URDF link is a ``BODY`` frame whose parent frame is the frame of its joint (``JOINT`` or
``FIXED_JOINT``), whose parent frame is the parent link's body.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

__all__ = ["UrdfRobot"]

_JOINT_FRAMES = (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT)


class UrdfRobot:
    """A robot of 1-DoF joints read from ``urdf_path`` (Pinocchio's ``buildModelFromUrdf``).

    Parameters
    ----------
    urdf_path : str or Path

    Attributes
    ----------
    urdf_path : Path
    model, data : pinocchio.Model, pinocchio.Data
    joint_names : list of str
        The movable joints, in the order of the joint vector ``q``.
    joints : dict of str to (str, str)
        ``{joint: (parent link, child link)}`` for every URDF joint (fixed ones included),
        parents before children.
    root_link : str
        The link no joint moves (the base).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        A joint with more than one position variable.
    """

    def __init__(self, urdf_path):
        path = Path(urdf_path)
        if not path.is_file():
            raise FileNotFoundError(f"urdf_path {path} does not exist")
        self.urdf_path = path
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        m = self.model
        multi = [m.names[j] for j in range(1, m.njoints) if m.joints[j].nq != 1]
        if multi:
            raise ValueError(f"{path}: joints {multi} have more than one position variable; "
                             "only 1-DoF joints are supported")
        self.joint_names = list(m.names)[1:]
        self.joints: dict[str, tuple[str, str]] = {}
        roots = []
        for f in m.frames:
            if f.type != pin.FrameType.BODY:
                continue
            j = m.frames[f.parentFrame]
            if f.parentFrame == 0 or j.type not in _JOINT_FRAMES or j.name == "universe":
                roots.append(f.name)
                continue
            self.joints[j.name] = (m.frames[j.parentFrame].name, f.name)
        if len(roots) != 1:
            raise ValueError(f"URDF {path} must have exactly one root link, found {roots}")
        self.root_link = roots[0]

    def link_placements(self, q) -> list[tuple[str, np.ndarray]]:
        """``(link, T_base_link)`` of every URDF link at joint values ``q``, parents first.

        Parameters
        ----------
        q : array_like, shape (nq,)
            Joint values (rad) in the order of :attr:`joint_names`.

        Returns
        -------
        list of (str, ndarray of shape (4, 4))
            ``T_base_link`` maps the link frame into the frame of :attr:`root_link`.
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.model.nq,):
            raise ValueError(f"q must have {self.model.nq} joint values, got {q.shape[0]}")
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return [(f.name, self.data.oMf[i].homogeneous.copy())
                for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY]
