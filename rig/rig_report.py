"""What a calibration reports besides its parameters: the loss, the corners it rejected, the
parameters' 1σ, the baseline's.

Shared by the stereo rig (:mod:`rig.pipeline`) and the one camera (:mod:`rig.monocular`).
"""

from __future__ import annotations

import numpy as np

from calibration import StereoCalibrationResult

__all__ = ["BOARD_UNIT", "DEFAULT_F_SCALE", "DEFAULT_LOSS", "baseline_std", "board_warp_dict",
           "loss_meta", "rejected_corner_list", "rejection_lines", "uncertainty_dict"]

#: The project's boards are in metres; their warp is reported in mm: (scale, unit).
BOARD_UNIT = (1000.0, "mm")


#: The default loss of ``rig calibrate`` and its inlier scale (px), chosen by measurement
#: (README, "Robust by default"): Huber at 1 px matches the linear loss on clean corners
#: (it is quadratic there) and bounds the pull of a mis-detected one; the rejection
#: threshold of :func:`calibration.calibrate_camera` is then max(5 σ_robust, 3 px).
DEFAULT_LOSS = "huber"
DEFAULT_F_SCALE = 1.0


def board_warp_dict(warp) -> dict | None:
    """A calibration's board warp (:class:`calibration.board_warp.WarpEstimate`) for its
    JSON file, in mm; None when the board was held flat (``--flat-board``)."""
    return None if warp is None else warp.to_dict(*BOARD_UNIT)


def loss_meta(loss: str, f_scale: float) -> dict:
    """``{"loss", "f_scale_px", "robust", "text"}`` of a calibration, for files and output."""
    robust = loss != "linear"
    default = (loss, f_scale) == (DEFAULT_LOSS, DEFAULT_F_SCALE)
    text = (f"loss {loss} (f_scale {f_scale:g} px{', the default' if default else ''}; "
            "outlier corners rejected, --loss linear turns it off)" if robust
            else "loss linear (no outlier rejection)")
    return {"loss": loss, "f_scale_px": float(f_scale), "robust": robust, "text": text}


def rejected_corner_list(views, result, camera: str, names) -> list[dict]:
    """The corners a robust calibration rejected, by frame and corner id.

    Parameters
    ----------
    views : list
        The calibrated views, each with ``frame`` and ``ids`` (board corner ids), in the
        order of ``result``'s views.
    result : CalibrationResult
        Its ``rejected`` (view index, index in the view, residual px).
    camera : str
        ``"left"``, ``"right"`` or the one camera's name.
    names : list of str
        The frame names (files) of ``views``.

    Returns
    -------
    list of dict
        ``{"camera", "frame", "name", "corner", "residual_px"}``, worst first.
    """
    out = [{"camera": camera, "frame": int(views[r.view].frame), "name": str(names[r.view]),
            "corner": int(views[r.view].ids[r.index]), "residual_px": float(r.residual)}
           for r in result.rejected]
    return sorted(out, key=lambda d: -d["residual_px"])


def rejection_lines(loss: dict, rejected: list[dict], limit: int = 20) -> list[str]:
    """The report's lines on the loss and the rejected corners (at most ``limit`` listed)."""
    lines = [f"{loss['text']}: {len(rejected)} corner{'' if len(rejected) == 1 else 's'} "
             "rejected"]
    lines += [f"  rejected {d['camera']} frame {d['frame']} corner {d['corner']}: "
              f"{d['residual_px']:.2f} px ({d['name']})" for d in rejected[:limit]]
    if len(rejected) > limit:
        lines.append(f"  ... and {len(rejected) - limit} more (all in the JSON file's meta)")
    return lines


def uncertainty_dict(stereo: StereoCalibrationResult) -> dict:
    """1σ of every parameter of a stereo calibration, JSON-friendly."""
    return {
        "std": {k: (np.asarray(v).tolist() if np.ndim(v) else float(v))
                for k, v in stereo.std.items()},
        "covariance_names": list(stereo.covariance_names),
        "covariance": np.asarray(stereo.covariance).tolist(),
        "sigma_px": stereo.sigma,
        "rms_px": {"left": stereo.rms_left, "right": stereo.rms_right, "both": stereo.rms},
        "epipolar_px": stereo.epipolar,
        "board_warp": board_warp_dict(stereo.board_warp),
        **({"noise": stereo.noise.to_dict()} if getattr(stereo, "noise", None) else {}),
    }


def baseline_std(stereo: StereoCalibrationResult) -> float:
    """1σ of the baseline ``|T|`` (metres), to first order from the covariance of T.

    ``σ² = uᵀ Σ_T u`` with ``u = T / |T|`` (the gradient of ``|T|``).
    """
    names = list(stereo.covariance_names)
    idx = [names.index(f"T.{a}") for a in "xyz"]
    cov_T = np.asarray(stereo.covariance)[np.ix_(idx, idx)]
    u = np.asarray(stereo.T, float).reshape(3)
    u = u / np.linalg.norm(u)
    return float(np.sqrt(u @ cov_T @ u))
