"""What a recording has logged so far, in summary: the plots' value and time ranges and the
box of the 3-D scene, from which its layout is built when the file closes
(:func:`rig.viz.layout.default_layout`: legends clear of the lines, the 3-D view framed).

World coordinates in metres; ``frame`` in frame numbers, ``sim_time`` in seconds.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LoggedExtents"]


class LoggedExtents:
    """Running extents of a recording's content.

    Attributes
    ----------
    plots : dict
        ``{"/entity/path": (series, lowest, highest)}`` of each scalar entity (finite
        values only).
    times : dict
        ``{timeline: (first, last)}`` of the scalar rows.
    scene : (array (3,), array (3,)) or None
        ``(lowest, highest)`` world corners of the box around the cameras' centres, the
        boards' points and the 3-D points (None: none yet).
    """

    def __init__(self):
        self.plots: dict[str, tuple[int, float, float]] = {}
        self.times: dict[str, tuple[float, float]] = {}
        self.scene: tuple[np.ndarray, np.ndarray] | None = None

    def add_scalars(self, path: str, values: np.ndarray, times: dict) -> None:
        """A scalar row ``values`` (N,) at ``path`` on ``times`` (``{timeline: value or
        None}``)."""
        for name, at in times.items():
            if at is not None:
                lo, hi = self.times.get(name, (np.inf, -np.inf))
                self.times[name] = (min(lo, float(at)), max(hi, float(at)))
        finite = values[np.isfinite(values)]
        if len(finite):
            key = "/" + path.strip("/")
            n, lo, hi = self.plots.get(key, (0, np.inf, -np.inf))
            self.plots[key] = (max(n, len(values)), min(lo, float(finite.min())),
                               max(hi, float(finite.max())))

    def add_points(self, points_world, pad: float = 0.0) -> None:
        """World points (…, 3) into the scene's box, ``pad`` (m) around them; of 20 points
        or more, their 2nd–98th percentiles, so that a stray point frames no view."""
        P = np.asarray(points_world, float).reshape(-1, 3)
        P = P[np.isfinite(P).all(axis=1)]
        if len(P):
            lo, hi = np.percentile(P, [2, 98] if len(P) >= 20 else [0, 100], axis=0)
            lo, hi = lo - pad, hi + pad
            self.scene = (lo, hi) if self.scene is None else (
                np.minimum(self.scene[0], lo), np.maximum(self.scene[1], hi))
