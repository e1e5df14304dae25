"""Parsers of point-correspondence text layouts (pure parsing of strings and arrays).

Zhang's 2000 layout: ``Model.txt`` holds the model plane, one square per line as
``x1 y1 x2 y2 x3 y3 x4 y4``; each ``dataN.txt`` holds the detected image corners of view N in
the same order and layout.  Reading the files is the caller's business (``rig`` does it).
"""

from __future__ import annotations

import numpy as np


def parse_zhang_points(text: str) -> np.ndarray:
    """Points of one Zhang-layout file, shape (N, 2), in file order."""
    vals = np.array(text.split(), dtype=float)
    if vals.size % 2:
        raise ValueError("a Zhang-layout file must hold an even number of values")
    return vals.reshape(-1, 2)
