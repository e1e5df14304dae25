"""Work arrays the detector reuses from frame to frame, one set per thread.

A frame's filters (:func:`rig.targets.grid.saddle_candidates`: the blur, the three second
derivatives, the response and its dilation) each need a full-frame float array.  A fresh
one each frame costs more than the filter that fills it: the allocator hands such sizes
back to the system when they are freed, and the next frame's pages are faulted in again
(measured on the bench's machine, a 1280 × 720 float32 array: 0.16 ms to fill once its
pages are in, 2.7 ms when two are fresh).  :func:`scratch` keeps one array per name and
thread, in a buffer of the largest size asked for (a board's box changes size from frame to
frame); what it returns is overwritten by the next call with the same name, so nothing that
leaves the detector may be a scratch array or a view of one.
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["scratch"]

_LOCAL = threading.local()


def scratch(name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
    """An uninitialised array of ``shape`` and ``dtype``, reused across calls of this thread.

    Parameters
    ----------
    name : str
        Which work array (one per use within a call: two live arrays need two names).
    shape : tuple of int
    dtype : numpy dtype

    Returns
    -------
    array
        Contents undefined; valid until the next ``scratch(name, ...)`` of this thread.
    """
    arrays = _LOCAL.__dict__.setdefault("arrays", {})
    buf, a = arrays.get(name, (None, None))
    dtype = np.dtype(dtype)
    if a is not None and a.shape == tuple(shape) and a.dtype == dtype:
        return a
    # One byte buffer per name, grown to the largest size asked for: a board's box changes
    # size from frame to frame, and a buffer per shape would be fresh pages every frame.
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if buf is None or buf.nbytes < nbytes:
        buf = np.empty(nbytes, np.uint8)
    a = buf[:nbytes].view(dtype).reshape(shape)
    arrays[name] = (buf, a)
    return a
