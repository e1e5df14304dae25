"""The cross-validation in every calibration: its two halves solved apart (issue 19 item 5).

With :data:`MIN_VIEWS` views or more, a calibration is solved again on its even views
(0, 2, 4 …) and on its odd views (1, 3, 5 …), with the same options (model, lens, loss).
If the calibration's uncertainty is honest, the two halves agree within it:

- each parameter by ``z = (a − b) / √(σa² + σb²)``: the intrinsics of every camera, the board
  warp's two coefficients (``warp.x``, ``warp.y``, when estimated) and, for a rig, ``T``
  (``T_right_left``'s translation); an honest σ gives ``|z| >`` :data:`Z_LIMIT` about once
  in 370 parameters;
- the projections, by the halves' projection difference (:func:`rig.quality.compare.diff_map`,
  mrcal's ``projection_diff`` after the best-fitting motion) at the boards' median distance,
  over the region both halves' views cover, against the sum of the two halves' predicted
  projection 1σ there; it should stay within :data:`RATIO_LIMIT` × that sum.

Where either fails, the figures say the σ leaves something out: too few views near the
image's edges and corners, a lens model too poor for the lens, a board that is not flat.
The result is a JSON-ready dict (``meta["halves"]`` of ``camera.json`` / ``rig.json``) with
one summary line (:func:`halves_line`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from calibration import CalibrationError, calibrate_camera, calibrate_stereo
from calibration.board_warp import WARP_NAMES
from calibration.camera import intrinsic_names
from calibration.rolling_shutter import LINE_DELAY_NAME, ImageVelocities
from calibration.splined import is_splined
from rig.quality.calibrations import result_cameras
from rig.quality.compare import diff_map
from rig.quality.uncertainty import default_distance

#: Fewest views (frame pairs for a rig) for the halves to be solved: 4 each.
MIN_VIEWS = 8
#: Largest |z| of an honest σ (once in 370).
Z_LIMIT = 3.0
#: Largest ratio of the halves' projection difference to the sum of their predicted 1σ.
RATIO_LIMIT = 2.0
#: Grid columns of the halves' projection difference.
GRID_WIDTH = 40

__all__ = ["MIN_VIEWS", "RATIO_LIMIT", "Z_LIMIT", "camera_halves", "halves_line",
           "parameter_z", "stereo_halves"]


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def _skipped(n: int, what: str) -> dict:
    return {"skipped": f"{n} {what} (the halves need {MIN_VIEWS})"}


def _warp_values(warp) -> dict[str, tuple[float, float]]:
    """``warp.x``, ``warp.y``: (value, σ) of a board warp (none without one)."""
    if warp is None:
        return {}
    return {n: (float(c), float(s)) for n, c, s in zip(WARP_NAMES, warp.coefficients, warp.std,
                                                       strict=True)}


def _camera_values(result) -> dict[str, tuple[float, float]]:
    """``name: (value, σ)`` of one camera's free intrinsics, its board warp and its rolling
    shutter's line delay."""
    params = dict(zip(intrinsic_names(result.camera.lens), result.camera.params, strict=True))
    rs = getattr(result, "rolling_shutter", None)
    return {**{n: (float(params[n]), float(result.std[n])) for n in result.free_names
               if _compared_name(result.camera.lens, n)},
            **_warp_values(getattr(result, "board_warp", None)),
            **({LINE_DELAY_NAME: (rs.line_delay, rs.std)} if rs is not None else {})}


def _compared_name(lens: str, name: str) -> bool:
    """Whether the halves compare a parameter by value: not a splined lens's control point
    (each half's grid spans its own core's field of view; the projections compare them)."""
    return not is_splined(lens) or name in intrinsic_names()[:5]


def _stereo_values(stereo) -> dict[str, tuple[float, float]]:
    """``name: (value, σ)`` of a rig's free intrinsics (``left.fx`` …), board warp and
    ``T.x`` … ."""
    sig = np.sqrt(np.diag(np.asarray(stereo.covariance, float)))
    out = _warp_values(getattr(stereo, "board_warp", None))
    for n, s in zip(stereo.covariance_names, sig, strict=True):
        side, name = n.split(".")
        if side in ("left", "right"):
            cam = getattr(stereo, side)
            if name == LINE_DELAY_NAME:
                out[n] = (getattr(stereo, f"rolling_shutter_{side}").line_delay, float(s))
                continue
            if not _compared_name(cam.lens, name):
                continue
            out[n] = (float(dict(zip(intrinsic_names(cam.lens), cam.params,
                                     strict=True))[name]), float(s))
        elif side == "T":
            out[n] = (float(stereo.T["xyz".index(name)]), float(s))
    return out


def parameter_z(a: dict, b: dict) -> dict:
    """``z = (a − b) / √(σa² + σb²)`` of the parameters two halves share.

    Parameters
    ----------
    a, b : dict
        ``name: (value, σ)`` of each half; parameters fixed in either (σ = 0) are left out.

    Returns
    -------
    dict
        ``z`` (``name: z``) and ``worst`` (``parameter``, ``z``, ``a``, ``sigma_a``, ``b``,
        ``sigma_b``; None when no parameter is shared).
    """
    z, worst = {}, None
    for n in a:
        if n not in b or not (a[n][1] > 0 and b[n][1] > 0):
            continue
        z[n] = (a[n][0] - b[n][0]) / np.hypot(a[n][1], b[n][1])
        if worst is None or abs(z[n]) > abs(z[worst]):
            worst = n
    return {"z": z, "worst": None if worst is None else {
        "parameter": worst, "z": z[worst], "a": a[worst][0], "sigma_a": a[worst][1],
        "b": b[worst][0], "sigma_b": b[worst][1]}}


def _projection(cams_a, cams_b) -> dict:
    """Per camera the halves' projection difference at their boards' median distance."""
    out = {}
    for a, b in zip(cams_a, cams_b, strict=True):
        distance = 0.5 * (default_distance(a) + default_distance(b))
        try:
            m = diff_map(a, b, distance, GRID_WIDTH)
        except Exception as exc:  # noqa: BLE001 - a check that cannot run says why, no more
            out[a.name] = {"error": str(exc)}
            continue
        out[a.name] = {"distance": distance, "median_px": m["median_px"],
                       "max_px": m["max_px"],
                       "predicted_sigma_sum_px": m["predicted_sigma_sum_px"],
                       "ratio_median": m["ratio"]["median"], "ratio_max": m["ratio"]["max"],
                       "covered_fraction": m["covered_fraction"]}
    return out


def _verdict(doc: dict, lens: str) -> dict:
    worst = doc["worst"]
    bad_z = worst is not None and abs(worst["z"]) > Z_LIMIT
    ratios = [p["ratio_max"] for p in doc["projection"].values()
              if p.get("ratio_max") is not None]
    bad_q = bool(ratios) and max(ratios) > RATIO_LIMIT
    doc["agree"] = not (bad_z or bad_q)
    doc["z_limit"], doc["ratio_limit"] = Z_LIMIT, RATIO_LIMIT
    doc["why"] = ([f"|z| {abs(worst['z']):.1f} > {Z_LIMIT:g}"] if bad_z else []) + (
        [f"projection difference {max(ratios):.1f}× > {RATIO_LIMIT:g}× predicted"]
        if bad_q else [])
    if not doc["agree"]:
        other = {"k1k2p1p2": "a richer lens (--lens k1k2p1p2k3, rational or fisheye)",
                 "k1k2p1p2k3": "a richer lens (--lens rational or fisheye)",
                 "rational": "the other wide-lens model (--lens fisheye)",
                 "fisheye": "the other wide-lens model (--lens rational)"}
        doc["advice"] = (f"more views near the image's edges and corners, "
                         f"{other.get(lens, 'another lens (--lens)')}, a flatter board")
    return doc


def _solve_halves(solve, n: int, what: str, progress: bool):
    """The even and odd halves' results, or the error that stopped one."""
    _say(progress, f"halves: solving the even and the odd {what} apart ({(n + 1) // 2} + "
         f"{n // 2}; --no-halves skips this) …")
    out = []
    for name, sl in (("even", slice(0, None, 2)), ("odd", slice(1, None, 2))):
        try:
            out.append(solve(sl))
        except CalibrationError as exc:
            return None, f"the {name} half did not calibrate: {exc}"
    return out, None


def camera_halves(object_points, image_points, image_size, *, model: str = "mao2004",
                  loss: str = "linear", f_scale: float = 1.0, lens: str = "k1k2p1p2",
                  progress: bool = False, path="camera.json", flat_board: bool = False,
                  image_velocities=None) -> dict:
    """The halves of one camera's calibration (see the module).

    Parameters
    ----------
    object_points, image_points : lists of arrays, shapes (N_i, 3), (N_i, 2)
        The calibration's views, in its order.
    image_size : (int, int)
    model, loss, f_scale, lens, flat_board, image_velocities
        The calibration's options (:func:`calibration.calibrate_camera`).
    progress : bool
        Say on stderr that the halves are being solved.
    path : path
        For messages.

    Returns
    -------
    dict
        ``views`` (even, odd), ``z``, ``worst``, ``projection`` (``camera``: ``distance``,
        ``median_px``, ``max_px``, ``predicted_sigma_sum_px``, ``ratio_median``,
        ``ratio_max``, ``covered_fraction``), ``agree``, ``advice`` (when not),
        ``seconds``; or ``skipped`` (why) alone.
    """
    n = len(object_points)
    if n < MIN_VIEWS:
        return _skipped(n, "views")
    t0 = time.perf_counter()
    halves, err = _solve_halves(
        lambda sl: calibrate_camera(list(object_points[sl]), list(image_points[sl]),
                                    image_size, model=model, loss=loss, f_scale=f_scale,
                                    lens=lens, flat_board=flat_board,
                                    image_velocities=_sliced(image_velocities, sl)), n,
        "views", progress)
    if err:
        return {"skipped": err}
    return _compared(halves, _camera_values, object_points, path, t0, lens)


def stereo_halves(object_points, left_points, right_points, image_size, *,
                  right_image_size=None, model: str = "mao2004", loss: str = "linear",
                  f_scale: float = 1.0, lens: str = "k1k2p1p2", progress: bool = False,
                  path="rig.json", flat_board: bool = False, image_velocities=None) -> dict:
    """The halves of a rig's calibration (see the module): z over both cameras' intrinsics
    (and line delays, with ``image_velocities``) and ``T``, the projection difference of
    each camera.

    Parameters as :func:`camera_halves`, with both cameras' corners and
    :func:`calibration.calibrate_stereo`'s ``right_image_size`` and ``image_velocities``
    (left, right); the same dict, with ``projection`` per camera (``left``, ``right``).
    """
    n = len(object_points)
    if n < MIN_VIEWS:
        return _skipped(n, "frame pairs")
    t0 = time.perf_counter()
    halves, err = _solve_halves(
        lambda sl: calibrate_stereo(list(object_points[sl]), list(left_points[sl]),
                                    list(right_points[sl]), image_size, model=model,
                                    right_image_size=right_image_size, loss=loss,
                                    f_scale=f_scale, lens=lens, flat_board=flat_board,
                                    image_velocities=None if image_velocities is None else
                                    tuple(_sliced(v, sl) for v in image_velocities)), n,
        "frame pairs", progress)
    if err:
        return {"skipped": err}
    return _compared(halves, _stereo_values, object_points, path, t0, lens)


def _sliced(velocities, sl: slice):
    """A half's image velocities (with their noise, when they carry it), or None."""
    if velocities is None:
        return None
    return velocities[sl] if isinstance(velocities, ImageVelocities) else list(velocities[sl])


def _compared(halves, values, object_points, path, t0: float, lens: str) -> dict:
    """The document of two solved halves (even, odd views): z of each parameter of
    ``values(result)``, each camera's projection difference, the seconds since ``t0``, the
    verdict."""
    a, b = halves
    n = len(object_points)
    doc = {"views": [(n + 1) // 2, n // 2],
           **parameter_z(values(a), values(b)),
           "projection": _projection(result_cameras(a, object_points[0::2], Path(path)),
                                     result_cameras(b, object_points[1::2], Path(path)))}
    doc["seconds"] = time.perf_counter() - t0
    return _verdict(doc, lens)


def _value(name: str, x: float) -> str:
    # T and the warp in board units (metres): shown in mm; pixels and coefficients as they are
    if name.startswith(("T.", "warp.")):
        return f"{1000 * x:.2f}"
    return f"{x:.2f}" if abs(x) >= 10 else f"{x:.4g}"


def halves_line(doc: dict | None) -> str | None:
    """The one summary line of :func:`camera_halves` / :func:`stereo_halves` (None without
    halves)."""
    if not doc:
        return None
    if "skipped" in doc:
        return f"halves: not checked: {doc['skipped']}"
    w = doc["worst"]
    unit = "" if not w else " mm" if w["parameter"].startswith(("T.", "warp.")) else \
        " px" if w["parameter"].split(".")[-1] in ("fx", "fy", "cx", "cy", "skew") else ""
    z = ("no shared parameter" if w is None else
         f"worst z {w['z']:+.1f} ({w['parameter']} {_value(w['parameter'], w['a'])} ± "
         f"{_value(w['parameter'], w['sigma_a'])} vs {_value(w['parameter'], w['b'])} ± "
         f"{_value(w['parameter'], w['sigma_b'])}{unit})")
    proj = "; ".join(
        f"{c}: {p['error']}" if "error" in p else
        f"{c} max {p['max_px']:.2f} px = {p['ratio_max']:.2f}× their predicted 1σ sum"
        for c, p in doc["projection"].items())
    head = f"halves (even/odd views, {doc['views'][0]} + {doc['views'][1]}): {z}; projection "
    d = next((p["distance"] for p in doc["projection"].values() if "distance" in p), None)
    head += "" if d is None else f"difference at {d:.3g} m: "
    verdict = ("agree" if doc["agree"] else
               f"DISAGREE ({', '.join(doc['why'])}): the σ leaves something out; try "
               f"{doc['advice']}")
    return f"{head}{proj} — {verdict}"
