"""The report folder of a calibration, written into the run's :class:`OutputSet`.

:func:`report_dir` is the folder a run writes (``--report DIR``, or ``report/`` beside the
first ``--out``; checked before any work); :func:`write_report` draws every figure
(:mod:`rig.report.errors`, :mod:`rig.report.coverage`, :mod:`rig.report.previews`) and the
page (:mod:`rig.report.html`) into temporaries of the set, so that the report is replaced
with the calibration's files or not at all.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import cv2

from rig.io.atomic import OutputSet, check_output_dir
from rig.report.coverage import coverage_figure, coverage_verdict
from rig.report.data import camera_data
from rig.report.errors import (
    per_view_figure,
    per_view_rows,
    residual_field_figure,
    residual_histogram_figure,
)
from rig.report.html import index_html
from rig.report.previews import (
    preview_view,
    rectified_preview,
    undistorted_preview,
    view_images,
)

__all__ = ["UNCERTAINTY_MAP", "report_dir", "write_report"]

#: The projection-uncertainty map beside the calibration's files, linked when it is there.
UNCERTAINTY_MAP = "uncertainty.png"


def report_dir(report, no_report: bool, first_out) -> Path | None:
    """The report folder of a run: ``report`` as given, else ``report/`` in the directory of
    the first ``--out``; None with ``--no-report``.  Checked writable (nothing created)."""
    if no_report:
        return None
    path = Path(report) if report is not None else Path(first_out).parent / "report"
    return check_output_dir(path, "--report")


def _save(fig, outputs: OutputSet, path: Path) -> None:
    # zlib level 3 (PIL's default 6): the encoding a third as long for ~10 % more bytes
    fig.savefig(outputs.path(path, make_parents=True), format="png",
                pil_kwargs={"compress_level": 3})


def _csv(rows: list, header: list) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([[r[0], *(f"{x:.6f}" for x in r[1:])] for r in rows])
    return buf.getvalue()


def _previews(calibration, cams, outputs: OutputSet, directory: Path, figures, notes):
    """The undistorted (first camera) and, for a rig, rectified preview of one kept view."""
    view = preview_view(cams[0].corners)
    label = cams[0].labels[view]
    try:
        images = view_images(calibration, view)
    except (OSError, ValueError) as exc:
        images, why = None, str(exc)
    else:
        why = "its images are not files and its frames were put in time"
    if images is None:
        notes.append(f"No preview: view {label} could not be read ({why}).")
        return
    png = [int(cv2.IMWRITE_PNG_COMPRESSION), 3]  # 9: seconds more for a few % less
    cv2.imwrite(str(outputs.path(directory / "undistorted.png", make_parents=True)),
                undistorted_preview(images[0], cams[0].camera, f"{cams[0].name} {label}"), png)
    figures.insert(1, ("undistorted.png", f"View {label} ({cams[0].name}) as recorded and "
                       "undistorted with the calibration (straight edges must look straight).",
                       False))
    if len(images) == 2:
        cv2.imwrite(str(outputs.path(directory / "rectified.png", make_parents=True)),
                    rectified_preview(calibration.rig, *images, label), png)
        figures.insert(1, ("rectified.png", f"View {label} rectified with the rig's chosen "
                           "rectification: each corner lies on the same green line in both.",
                           False))


def _headline(calibration) -> str:
    """Views and the calibration's own RMS reprojection error per camera."""
    if hasattr(calibration, "stereo"):
        s = calibration.stereo
        return (f"{len(calibration.detections.views)} views; RMS reprojection error left "
                f"{s.rms_left:.3f} px, right {s.rms_right:.3f} px; baseline "
                f"{1e3 * s.baseline:.2f} mm; lens {s.left.lens}.")
    r = calibration.result
    return (f"{len(calibration.detections.views)} views; RMS reprojection error "
            f"{r.rms:.3f} px; lens {r.camera.lens}.")


def write_report(calibration, directory, outputs: OutputSet, summary: str) -> dict:
    """Draw the report of ``calibration`` into ``directory`` (files of ``outputs``).

    Parameters
    ----------
    calibration : rig.pipeline.RigCalibration or rig.monocular.CameraCalibration
    directory : path
        From :func:`report_dir`.
    outputs : OutputSet
        The run's set (committed by its owner, with the calibration's files).
    summary : str
        The printed summary, shown on the page.

    Returns
    -------
    dict
        What ``report.json`` holds: per-view errors, the coverage verdicts, the files.
    """
    directory = Path(directory)
    cams = camera_data(calibration)
    figures: list[tuple[str, str, bool]] = []  # (file, caption, half width)
    notes: list[str] = []
    _save(per_view_figure(cams), outputs, directory / "per_view_errors.png")
    figures.append(("per_view_errors.png", "RMS reprojection error of each kept view, per "
                    "camera; dashed: the mean of the views (numbers in per_view_errors.csv).",
                    False))
    verdicts = {c.name: coverage_verdict(c) for c in cams}
    _save(coverage_figure(cams), outputs, directory / "coverage.png")
    figures.append(("coverage.png", "Every kept corner over the image (red: an empty "
                    "third) and ROS's X/Y/size/skew coverage bars.", False))
    for c in cams:
        for kind, draw, caption in (
                ("residual_field", residual_field_figure, "residuals at their corners "
                 "(a pattern, not noise, means a lens model too simple or a bad view)"),
                ("residual_histogram", residual_histogram_figure, "residual components "
                 "against the normal density of their σ")):
            name = f"{kind}_{c.name}.png"
            _save(draw(c), outputs, directory / name)
            figures.append((name, f"{c.name}: {caption}.", True))
    _previews(calibration, cams, outputs, directory, figures, notes)
    out_dir = directory.resolve().parent
    pending = [d for d in outputs.destinations if d.name == UNCERTAINTY_MAP]
    for path in pending or [out_dir / UNCERTAINTY_MAP]:
        if path in pending or path.is_file():
            rel = os.path.relpath(Path(path).resolve(), directory.resolve())
            figures.append((Path(rel).as_posix(), "Projection uncertainty of the "
                            "calibration (1σ, px) over the image.", False))
    rows = per_view_rows(cams)
    header = ["view", *(f"rms_{c.name}_px" for c in cams)]
    (outputs.path(directory / "per_view_errors.csv")).write_text(_csv(rows, header))
    doc = {"per_view_rms_px": {c.name: [float(x) for x in c.per_view_rms] for c in cams},
           "views": cams[0].labels, "coverage": verdicts,
           "files": [f for f, *_ in figures], "notes": notes}
    outputs.path(directory / "report.json").write_text(json.dumps(doc, indent=1) + "\n")
    title = "Calibration report: " + (" and ".join(c.name for c in cams) if len(cams) > 1
                                      else "one camera")
    outputs.path(directory / "index.html").write_text(
        index_html(title, _headline(calibration), summary,
                   {k: v["verdict"] for k, v in verdicts.items()}, figures, notes),
        encoding="utf-8")
    return doc
