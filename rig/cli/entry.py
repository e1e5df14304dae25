"""The ``rig`` command line: its parser, made of the commands' own (one module each), and
:func:`main`, which runs one command and turns its errors into exit codes.

Subcommands
-----------
rig calibrate-points FILE   calibrate one camera from a correspondence file
rig experiment paper-sim    the paper's §4.1 simulation (Figures 2 and 3)
rig synth                   write a synthetic recorded stereo sequence with ground truth
rig calibrate               calibrate a stereo rig from two recorded sequences
rig triangulate             3D points (with uncertainty) from a calibrated rig
rig guide                   drive the (simulated) Puma560 over CAN to a target
rig demo                    the whole mission on the embedded synthetic rig
rig accuracy                map the predicted tool-tip 1σ over the workspace
rig uncertainty FILE        map a calibration's projection uncertainty (px)
rig compare A B             map the projection difference of two calibrations (px)
rig undistort CAL.json      cv2.remap tables that undistort or rectify images (any lens)
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import traceback

from rig.cli import (
    accuracy,
    calibrate,
    calibrate_points,
    demo,
    experiment,
    guide,
    synth,
    triangulate,
    uncertainty,
    undistort,
)
from rig.cli.numbers import OptionParser
from rig.errors import RigError, Terminated


def build_parser() -> argparse.ArgumentParser:
    p = OptionParser(
        prog="rig", description="Stereo-rig calibration (Mao, Zou & Zhu 2004 two-stage method), "
        "triangulation and Puma560 guidance over CAN, visualized in rerun.")
    sub = p.add_subparsers(dest="command", required=True)
    # in this order in ``rig --help``
    for command in (calibrate_points, experiment, synth, calibrate, triangulate, demo, guide,
                    accuracy, uncertainty, undistort):
        command.add_parser(sub)
    return p


def _known_errors() -> tuple[type[BaseException], ...]:
    """The errors that end in one line and exit 2: :class:`rig.errors.RigError`,
    ``calibration.CalibrationError``, ``guidance.GuidanceError``.

    Those packages are only looked up if already imported (an error cannot come from a
    package that was never loaded, and ``guidance`` takes a second to import).
    """
    known: list[type[BaseException]] = [RigError]
    for module, name in (("calibration.errors", "CalibrationError"),
                         ("guidance.errors", "GuidanceError")):
        if module in sys.modules:
            known.append(getattr(sys.modules[module], name))
    return tuple(known)


class _PipeSafeStdout:
    """``sys.stdout`` that ends quietly on a broken pipe (``rig … | head -1``).

    The Python documentation's recipe: once the reader has gone, point the file descriptor
    at ``/dev/null`` so that the rest of the run (which still writes its files) and the
    final flush succeed; later output is dropped.
    """

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def _silence(self) -> None:
        self.broken = True
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._silence()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._silence()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None) -> int:
    """Run one ``rig`` command; returns the exit code.

    0: done.  2: a known error (bad input, a failed calibration, an unreachable target, …)
    printed as one line naming the file, frame or parameter.  1: anything else, which is a
    bug: its traceback is printed.  130: Ctrl-C; 143: SIGTERM (temporary files removed).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0), or an option refused in one line (2)
        return int(exc.code or 0)
    from rig.io.atomic import sigterm_raises

    stdout = sys.stdout
    sys.stdout = guard = _PipeSafeStdout(stdout)
    try:
        with sigterm_raises():
            code = int(args.func(args) or 0)
            guard.flush()
            return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"rig {args.command}: terminated (SIGTERM); temporary files removed",
              file=sys.stderr)
        return 143
    except _known_errors() as exc:
        guard.flush()
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception:
        guard.flush()
        traceback.print_exc()
        print(f"rig {args.command}: internal error (a bug, please report it with the "
              "traceback above)", file=sys.stderr)
        return 1
    finally:
        sys.stdout = stdout


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
