"""The files of a calibrated rig, written as one set: rig files by extension, ROS camera_info."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from rig.io.atomic import OutputSet
from rig.stereo.rig import StereoRig

__all__ = ["rig_output_paths", "write_rig_outputs"]


def rig_output_paths(outputs, camera_info_dir=None) -> list[Path]:
    """Every file that :func:`write_rig_outputs` will write, checked before any work.

    Parameters
    ----------
    outputs : list of path
        Rig files (``.yaml``/``.yml``/``.xml`` OpenCV, ``.json`` project format).
    camera_info_dir : path, optional
        Directory of the ROS camera_info ``left.yaml``/``right.yaml``.

    Returns
    -------
    paths : list of pathlib.Path
        The rig files, then the two camera_info files.

    Raises
    ------
    OutputPathError
        A wrong extension, an unwritable path, a ``camera_info_dir`` that is a file, or one
        file given twice (named).
    """
    from rig.io.atomic import check_distinct_outputs, check_output_dir, check_output_file
    from rig.io.rigfiles import JSON_SUFFIXES, OPENCV_SUFFIXES

    paths = [check_output_file(out, "--out", OPENCV_SUFFIXES + JSON_SUFFIXES)
             for out in outputs]
    if camera_info_dir is not None:
        directory = check_output_dir(camera_info_dir, "--camera-info")
        paths += [directory / "left.yaml", directory / "right.yaml"]
    return check_distinct_outputs(paths)


def write_rig_outputs(rig: StereoRig, outputs, camera_info_dir=None,
                      output_set: OutputSet | None = None) -> list[Path]:
    """Write the rig in every requested format (chosen by extension), as one set.

    Every file is written to a temporary first; only when all are complete are they renamed
    onto their destinations (:class:`rig.io.atomic.OutputSet`), so that a failure replaces
    none of them.

    Parameters
    ----------
    rig : StereoRig
    outputs : list of path
        See :func:`rig_output_paths` (checked here too).
    camera_info_dir : path, optional
        Also ROS camera_info ``left.yaml``/``right.yaml`` in this directory (created).
    output_set : OutputSet, optional
        Add the files to this set (its owner commits them, with its other files); default:
        a set of their own, committed before returning.

    Returns
    -------
    paths : list of pathlib.Path
    """
    from rig.io.camera_info import save_camera_info
    from rig.io.rigfiles import save_rig

    paths = rig_output_paths(outputs, camera_info_dir)
    n_rig = len(outputs)
    with contextlib.ExitStack() as stack:
        outs = output_set if output_set is not None else stack.enter_context(OutputSet())
        for p in paths[:n_rig]:
            save_rig(rig, outs.path(p, make_parents=True))
        if camera_info_dir is not None:
            # A trailing separator: a directory, even before it exists.
            save_camera_info(rig, os.path.join(camera_info_dir, ""), output_set=outs)
    return paths
