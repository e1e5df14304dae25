"""``rig calibrate --images``: calibrate one camera from its images or video (the options
are ``rig calibrate``'s, :mod:`rig.cli.calibrate`); and the uncertainty map that both kinds
of ``rig calibrate`` write beside their outputs and log into their recording
(:func:`map_paths`, :func:`uncertainty_maps`, :func:`started_uncertainty_maps`,
:func:`log_maps`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from rig.cli.options import check_recording_path, loss_options
from rig.cli.report_options import left_out, report_folder, write_report
from rig.errors import CliError


def cmd_calibrate_camera(args) -> int:
    """``rig calibrate --images``: one camera (see :mod:`rig.monocular`)."""
    from rig.io.atomic import OutputSet
    from rig.io.camerafiles import camera_output_paths, write_camera_outputs
    from rig.monocular import calibrate_camera_images

    if args.left or args.right or args.bag or args.side_by_side or args.sync not in (None, "none"):
        raise CliError("--images calibrates one camera: drop --left/--right/--side-by-side/"
                       "--bag/--sync (or drop --images for a stereo rig)")
    outs = args.out or ["camera.yaml"]
    # Every output checked before the detection pass, not after it.
    maps = map_paths(outs, args, camera_output_paths(outs, args.camera_info))
    check_recording_path(args.recording)
    report = report_folder(args, outs[0])
    cc = calibrate_camera_images(args.images, args.board, model=args.model,
                                 max_views=args.max_views,
                                 out_dir=Path(outs[0]).resolve().parent,
                                 progress=not args.quiet, cache=not args.no_cache,
                                 lens=args.lens, halves=not args.no_halves,
                                 **loss_options(args), left_out=left_out(args),
                                 views=args.views, rolling_shutter=args.rolling_shutter,
                                 fps=args.fps)
    print(cc.summary())
    # One set: the recording and every camera file are replaced together, or none is.
    with OutputSet() as output_set:
        unc = uncertainty_maps(cc.result, [v.object_points for v in cc.detections.views],
                               maps, outs[0], output_set)
        if args.recording:
            from rig.viz.layout import default_layout
            from rig.viz.recording import Recording
            from rig.viz.stages import log_camera_calibration

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=default_layout(
                               robot=False, camera_views=("camera",),
                               uncertainty_maps=tuple(m["camera"] for m in unc))) as rec:
                log_camera_calibration(rec, cc)
                log_maps(rec, unc)
        write_camera_outputs(cc, outs, camera_info_dir=args.camera_info,
                             output_set=output_set)
        write_report(cc, report, output_set)
        written = output_set.destinations
    for p in written:
        print(f"wrote {p}")
    return 0


def map_paths(outs, args, taken) -> list:
    """The uncertainty map's files beside the first output (none with
    ``--no-uncertainty-map``), checked before any work, and distinct from the other outputs."""
    if args.no_uncertainty_map:
        return []
    from rig.io.atomic import check_distinct_outputs
    from rig.quality.uncertainty import map_output_paths

    paths = map_output_paths(outs[0])
    check_distinct_outputs([*taken, *paths], "by --out and the uncertainty map (give "
                           "--no-uncertainty-map, or another --out name)")
    return paths


def uncertainty_maps(result, board_points, paths, first_out, output_set) -> list[dict]:
    """Write the uncertainty map of a calibration in memory into ``output_set`` (nothing
    without ``paths``); its maps, for the recording."""
    return started_uncertainty_maps(result, board_points, paths, first_out, output_set,
                                    fork=False)()


class _Reserved:
    """Temporaries of an :class:`~rig.io.atomic.OutputSet` taken by the caller, for a child
    process to write (the set renames them on commit; a child's own ``path()`` would not
    reach the caller's set)."""

    def __init__(self, output_set, paths):
        self._tmp = {Path(p): output_set.path(p, make_parents=True) for p in paths}

    def path(self, destination, make_parents: bool = False) -> Path:
        return self._tmp[Path(destination)]


def started_uncertainty_maps(result, board_points, paths, first_out, output_set,
                             fork: bool = True):
    """:func:`uncertainty_maps` computed and written in a forked child (:mod:`rig.beside`)
    while the caller goes on (the report: each about a second and a half of CPU on the
    2-minute recording's rig); returns the function that waits for it, prints the map's
    summary lines and returns the maps.  Its files are in ``output_set`` from now on."""
    if not paths:
        return list
    if getattr(result, "normal_blocks", None) is None:  # nothing to propagate: say so, go on
        print("rig calibrate: warning: this calibration carries no covariance of its poses; "
              "no uncertainty map written", file=sys.stderr)
        return list
    from rig.beside import Beside
    from rig.quality.calibrations import result_cameras
    from rig.quality.uncertainty import calibration_map_files, summary_lines

    cams = result_cameras(result, board_points, first_out)
    job = Beside(calibration_map_files, (cams, paths, _Reserved(output_set, paths),
                                         Path(first_out).name), fork=fork)

    def finished() -> list[dict]:
        doc, maps = job.result()
        for line in summary_lines(doc):
            print(line)
        return maps

    return finished


def log_maps(rec, maps) -> None:
    """The maps into the recording (:func:`rig.viz.stages.log_uncertainty_maps`)."""
    if maps:
        from rig.viz.stages import log_uncertainty_maps

        log_uncertainty_maps(rec, maps)
