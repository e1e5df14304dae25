"""``rig calibrate --lens auto``: the lens chosen by cross-validation before the calibration.

:func:`calibration.lens_selection.select_lens` on one camera's kept views, the folds dealt
by the view selection's own measures (ROS's X, Y, size and skew of the board, scaled by
their ranges, as :func:`rig.detection.selection.select_views` uses them).  A stereo rig is decided
on its left camera's views: both cameras of a rig are calibrated with one lens
(:func:`calibration.calibrate_stereo`), and the selection's cost (4 lenses × 5 folds of
calibrations) is paid once.  The chosen lens and the table go into the files as
``meta["lens"]`` and ``meta["lens_selection"]`` (:meth:`LensSelection.to_dict`).
"""

from __future__ import annotations

import numpy as np

from calibration import CalibrationError
from calibration.lens_selection import ALL_CANDIDATES, LensSelection, select_lens
from rig.detection.selection import selection_features
from rig.errors import RigCalibrationError

#: ``--lens`` value that asks for the selection.
AUTO = "auto"


def auto_lens(board, ids, object_points, corners, image_size, where: str, *,
              model: str = "mao2004", loss: str = "linear",
              f_scale: float = 1.0) -> LensSelection:
    """The lens of one camera's views by cross-validation.

    Parameters
    ----------
    board : Board
        The detections' board (for the view measures).
    ids : list of int arrays, shape (N_i,)
        Corner ids of each view.
    object_points, corners : lists of arrays, shapes (N_i, 3) and (N_i, 2)
    image_size : (width, height)
    where : str
        The input, for the error message.
    model, loss, f_scale
        As the calibration that follows (every fold's calibration uses them).

    Returns
    -------
    LensSelection

    Raises
    ------
    RigCalibrationError
        Too few views to cross-validate, or every lens failed.
    """
    feats = np.array([selection_features(board, i, uv, image_size)
                      for i, uv in zip(ids, corners, strict=True)])
    try:
        return select_lens(object_points, corners, image_size, features=feats, model=model,
                           loss=loss, f_scale=f_scale, candidates=ALL_CANDIDATES)
    except CalibrationError as exc:
        raise RigCalibrationError(f"--lens auto on {where}: {exc}; record more views or "
                                  "pass --lens") from exc
