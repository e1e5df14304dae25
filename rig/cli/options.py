"""The options and checks that several ``rig`` commands share."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from rig.cli import numbers
from rig.errors import CliError, quote


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None


_VIEW_RANGE = re.compile(r"^\s*([0-9]{1,9})\s*(?:-\s*([0-9]{1,9})\s*)?$")  # ASCII digits only



def parse_views(text: str, n: int) -> list[int]:
    """'1-3' or '1,2,5' (1-based, as in the paper's tables) to 0-based indices.

    Each range is checked against ``n`` before it is expanded, so that ``1-99999999`` is a
    short error, not a list of a hundred million numbers.
    """
    out: list[int] = []
    for part in text.split(","):
        m = _VIEW_RANGE.match(part)
        if m is None:
            raise CliError(f"--views {quote(text)}: expected e.g. 1-3 or 1,2,5; "
                           f"{quote(part)} is not a view number or range")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        if b < a:
            raise CliError(f"--views {quote(text)}: {quote(part)} runs backwards")
        if a < 1 or b > n:
            raise CliError(f"--views {quote(text)}: views are numbered 1..{n}, got "
                           f"{quote(part.strip())}")
        out.extend(range(a, b + 1))
    if len(set(out)) < len(out):
        twice = sorted({v for v in out if out.count(v) > 1})[:5]
        raise CliError(f"--views {quote(text)}: views {twice} are given more than once; "
                       "name each view once")
    return [v - 1 for v in out]


def check_at_least(args, **minimum) -> None:
    """Each named option must be ≥ its minimum (``frames=1`` checks ``--frames``)."""
    for name, low in minimum.items():
        value = getattr(args, name)
        if not value >= low:  # also NaN
            raise CliError(f"--{name.replace('_', '-')} must be ≥ {low}, got {value}")


def check_out_dir(out: Path, force: bool) -> None:
    from rig.io.atomic import check_output_dir

    check_output_dir(out, "--out")
    if out.exists() and any(out.iterdir()) and not force:
        raise CliError(f"{out} exists and is not empty; pass --force to write into it "
                       "(files of the same name are replaced)")


def check_recording_path(path) -> None:
    """A ``--recording`` must be a writable ``.rrd`` path (checked before any work)."""
    if path:
        from rig.io.atomic import check_output_file

        check_output_file(path, "--recording", (".rrd",))


def loss_options(args) -> dict:
    """``loss`` and ``f_scale`` as given (the pipeline's robust defaults otherwise), and
    ``flat_board``."""
    return {k: v for k, v in (("loss", args.loss), ("f_scale", args.f_scale),
                              ("flat_board", getattr(args, "flat_board", False)))
            if v is not None}


def add_loss_options(parser, default: str = "huber") -> None:
    """The solve's options ``--loss``, ``--f-scale`` and ``--flat-board`` (read back by
    :func:`loss_options`)."""
    parser.add_argument("--loss", choices=["linear", "huber", "soft_l1", "cauchy", "arctan"],
                        help=f"stage-2 loss (default {default}: robust, outlier corners "
                        "rejected and listed; linear turns it off)")
    parser.add_argument("--f-scale", type=numbers.loss_scale,
                        help="robust loss inlier scale (px, default 1)")
    parser.add_argument("--flat-board", action="store_true",
                        help="hold the board flat (default: estimate its warp, mrcal's "
                        "two-parameter paraboloid, reported in mm with its 1σ)")


def add_view_options(parser) -> None:
    """``--max-views`` and ``--views`` (:func:`rig.detection.selection.choose_views`)."""
    parser.add_argument("--max-views", type=numbers.count, default=40,
                        help="most views (frame pairs) the calibration keeps (default 40)")
    parser.add_argument("--views", choices=["design", "spread"], default="design",
                        help="how they are chosen: design (default): those that most lower "
                        "the σ of the focal lengths and the baseline (one camera: and the "
                        "principal point), an A-optimal design; spread: over ROS's coverage "
                        "measures (X, Y, size, skew)")


def add_lens_options(parser, lenses) -> None:
    """``--lens`` (one of ``lenses``, ``splined`` or ``auto``) and ``--spline-knots``."""
    parser.add_argument("--lens", choices=(*lenses, "splined", "auto"), default="k1k2p1p2",
                        help="distortion model of both cameras (default the paper's k1k2p1p2; "
                        "k1k2p1p2k3 and rational as OpenCV, fisheye as cv2.fisheye; splined: "
                        "a stereographic core with a B-spline correction field, as mrcal's; "
                        "auto: the simplest the views support, by cross-validation, table in "
                        "the report)")
    parser.add_argument("--spline-knots", type=numbers.spline_knots, metavar="NxM",
                        help="with --lens splined: control points of its grid across and "
                        "down the image (default one per ~80 px of the longer side, 16x9 at "
                        "1280x720)")


def lens_option(args) -> str:
    """The lens ``--lens`` and ``--spline-knots`` ask for (``splined-NxM`` with knots)."""
    knots = getattr(args, "spline_knots", None)
    if knots is not None and args.lens != "splined":
        raise CliError(f"--spline-knots is for --lens splined, not --lens {args.lens}")
    return f"splined-{knots[0]}x{knots[1]}" if knots else args.lens
