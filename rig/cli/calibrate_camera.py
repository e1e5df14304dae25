"""``rig calibrate --images``: calibrate one camera from its images or video (the options
are ``rig calibrate``'s, :mod:`rig.cli.calibrate`).
"""

from __future__ import annotations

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
    camera_output_paths(outs, args.camera_info)
    check_recording_path(args.recording)
    report = report_folder(args, outs[0])
    cc = calibrate_camera_images(args.images, args.board, model=args.model,
                                 max_views=args.max_views,
                                 out_dir=Path(outs[0]).resolve().parent,
                                 progress=not args.quiet, cache=not args.no_cache,
                                 lens=args.lens, **loss_options(args), left_out=left_out(args))
    print(cc.summary())
    # One set: the recording and every camera file are replaced together, or none is.
    with OutputSet() as output_set:
        if args.recording:
            from rig.viz.recording import Recording
            from rig.viz.stages import default_blueprint, log_camera_calibration

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=default_blueprint(
                               robot=False, camera_views=("camera",))) as rec:
                log_camera_calibration(rec, cc)
        write_camera_outputs(cc, outs, camera_info_dir=args.camera_info,
                             output_set=output_set)
        write_report(cc, report, output_set)
        written = output_set.destinations
    for p in written:
        print(f"wrote {p}")
    return 0
