"""The demo's report: the numbers against the ground truth (``report.json``) and the lines
``rig demo`` prints."""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import numpy as np

from calibration.poses import invert_transform

if TYPE_CHECKING:
    from guidance import RegistrationResult
    from rig.demo.guidance import Move
    from rig.pipeline import RigCalibration
    from rig.synth.scenario import Scenario


def demo_report(rc: RigCalibration, scen: Scenario, reg: RegistrationResult, found: dict,
                moves: list[Move], pixel_sigma: float | None = None) -> dict:
    """The report's numbers against the ground truth ``scen`` (``report.json`` less its
    ``config``, ``seed``, ``out_dir`` and ``timings_s``): cameras, stereo, registration
    (``reg``, a ``guidance.RegistrationResult``), triangulation of ``found`` (its
    covariances propagated from ``pixel_sigma``, px, the corner noise pooled from the
    sheets' residuals) and guidance.  A target's 1σ is given in the left camera frame
    (``sigma_mm``) and in the base frame (``sigma_base_mm``)."""
    from calibration.poses import rvec_from_rotation

    est, rig_true = rc.rig, scen.rig
    cams = {}
    for side in ("left", "right"):
        c, t = getattr(est, side), getattr(rig_true, side)
        std = rc.stereo.std
        cams[side] = {n: {"estimate": float(c.params[i]), "truth": float(t.params[i]),
                          "error": float(c.params[i] - t.params[i]),
                          "sigma": float(std.get(f"{side}.{n}", 0.0))}
                      for i, n in enumerate(("fx", "fy", "cx", "cy", "skew", "k1", "k2",
                                             "p1", "p2")) if n != "skew"}
    rot_err = float(np.rad2deg(np.linalg.norm(rvec_from_rotation(est.R @ rig_true.R.T))))
    T_err = invert_transform(scen.T_base_cam) @ reg.T_base_cam
    tri = {}
    R_base_cam = reg.T_base_cam[:3, :3]
    for k, t in found.items():
        X_true = (invert_transform(scen.T_base_cam) @ scen.T_base_targets[k])[:3, 3]
        tri[k] = {"error_mm": 1000 * float(np.linalg.norm(t.X_left - X_true)),
                  "sigma_mm": 1000 * np.sqrt(np.diag(t.covariance)),
                  "sigma_base_mm": 1000 * np.sqrt(np.diag(
                      R_base_cam @ t.covariance @ R_base_cam.T)),
                  "reprojection_px": t.reprojection_error}
    tip = [m.tool_tip_error_mm for m in moves]
    tip_open = [m.open_loop_error_mm for m in moves]
    between = [m.path_deviation_mm for m in moves[1:]]  # from the previous target
    return {
        "noise": {"pixel_sigma_px": pixel_sigma,
                  "source": f"pooled from the triangulation residuals of the {len(found)} "
                            "target sheets (1σ per coordinate)"},
        "cameras": cams,
        "stereo": {"rms_px": rc.stereo.rms, "rms_left_px": rc.stereo.rms_left,
                   "rms_right_px": rc.stereo.rms_right, "views": len(rc.detections.views),
                   "baseline_m": est.baseline, "baseline_true_m": rig_true.baseline,
                   "baseline_error_pct": 100 * (est.baseline - rig_true.baseline)
                   / rig_true.baseline, "rotation_error_deg": rot_err,
                   "vertical_disparity_px": rc.vertical_disparity},
        "registration": {"rms_mm": 1000 * reg.rms, "max_mm": 1000 * reg.max_residual,
                         "visits": reg.n_visits,
                         "T_base_cam_rotation_error_deg": float(np.rad2deg(np.linalg.norm(
                             rvec_from_rotation(T_err[:3, :3])))),
                         "T_base_cam_translation_error_mm": 1000 * float(np.linalg.norm(
                             T_err[:3, 3])),
                         "marker_offset_error_mm": 1000 * float(np.linalg.norm(
                             reg.marker_flange - scen.marker_offset))},
        "triangulation": tri,
        "tool_tip_sigma_mm": {m.target: m.tool_tip_sigma_mm for m in moves},
        "guidance": {"moves": [asdict(m) for m in moves],
                     "max_tool_tip_error_mm": max(tip) if tip else None,
                     "max_open_loop_error_mm": max(tip_open) if tip_open else None,
                     "corrections": sum(m.corrections for m in moves),
                     "max_path_deviation_mm": max(between) if between else None,
                     "targets_reached": len(moves),
                     "targets_total": len(scen.T_base_targets)},
    }


def report_text(r: dict) -> str:
    """The report (as :func:`run_demo` returns it) as the lines ``rig demo`` prints."""
    lines = ["== rig demo report"]
    noise = r.get("noise") or {}
    if noise.get("pixel_sigma_px"):
        lines.append(f"corner noise {noise['pixel_sigma_px']:.4f} px, {noise['source']}: "
                     "every 1σ below is propagated from it (a closed loop's from the residuals "
                     "of its own look)")
    for side, c in r["cameras"].items():
        lines.append(f"{side} (px; k, p unitless): " + "  ".join(
            f"{n} {v['estimate']:.4g} ({v['error']:+.2g} ±{v['sigma']:.2g})"
            for n, v in c.items()))
    s = r["stereo"]
    lines.append(f"stereo: rms {s['rms_px']:.3f} px over {s['views']} views, baseline "
                 f"{s['baseline_m'] * 1000:.3f} mm ({s['baseline_error_pct']:+.3f} %), "
                 f"rotation error {s['rotation_error_deg']:.4f}°")
    g = r["registration"]
    lines.append(f"registration: {g['visits']} visits, residual rms {g['rms_mm']:.3f} mm, "
                 f"T_base_cam error {g['T_base_cam_translation_error_mm']:.2f} mm / "
                 f"{g['T_base_cam_rotation_error_deg']:.4f}°, marker offset error "
                 f"{g['marker_offset_error_mm']:.2f} mm")
    for k, t in r["triangulation"].items():
        sigma = t.get("sigma_base_mm", t["sigma_mm"])
        frame = "base" if "sigma_base_mm" in t else "left camera"
        lines.append(f"target {k}: triangulation error {t['error_mm']:.3f} mm "
                     f"(1σ along {frame} x, y, z {np.round(sigma, 3).tolist()} mm)")
    for m in r["guidance"]["moves"]:
        sig = m.get("tool_tip_sigma_mm") or {}
        pred = "".join(f", predicted 1σ {name.replace('_', ' ')} {sig[name]['norm']:.3f} mm"
                       for name in ("open_loop", "closed_loop") if name in sig)
        lines.append(f"target {m['target']}: tool tip {m['tool_tip_error_mm']:.3f} mm from the "
                     f"true target (open loop {m['open_loop_error_mm']:.3f} mm, "
                     f"{_count(m['corrections'], 'correction')}: {m['loop_status']}{pred}; "
                     f"{m['branch']}, {m['path']} path, at most "
                     f"{m.get('path_deviation_mm', float('nan')):.1f} mm off the straight "
                     f"segment, arrival {m['arrival_error'] * 1e3:.4f} mm)")
    gg = r["guidance"]
    lines.append(f"reached {gg['targets_reached']}/{gg['targets_total']} targets, worst tool "
                 f"tip error {gg['max_tool_tip_error_mm']:.3f} mm (open loop "
                 f"{gg['max_open_loop_error_mm']:.3f} mm, "
                 f"{_count(gg['corrections'], 'correction')})"
                 + ("" if gg.get("max_path_deviation_mm") is None else
                    f"; tool paths between neighbouring targets at most "
                    f"{gg['max_path_deviation_mm']:.1f} mm off the straight segments"))
    if "timings_s" in r:
        lines.append("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in
                                              r["timings_s"].items()))
    return "\n".join(lines)


def _count(n: int, noun: str) -> str:
    """``1 correction``, ``0 corrections``, ``3 corrections``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
