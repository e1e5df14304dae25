"""The viewer layout of the recordings (rerun blueprints): the 3-D world, the camera views,
the plots in tabs and the text log, and the timeline the viewer opens on.

:func:`default_blueprint` is the layout; :func:`default_layout` builds it when the file
closes (:class:`rig.viz.recording.Recording` ``blueprint=``), from what was logged: the
plots' ranges place each time-series legend clear of the lines
(:mod:`rig.viz.plot_legend`), the scene's box frames the 3-D view (:func:`scene_eye`).
The entities are those of :mod:`rig.viz.stages`.
"""

from __future__ import annotations

import numpy as np

from rig.viz.plot_legend import plot_height, time_series_view
from rig.viz.recording import FRAME_TIMELINE, SIM_TIMELINE

__all__ = ["CALIBRATION_PLOTS", "ROBOT_PLOTS", "default_blueprint", "default_layout",
           "log_view", "scene_eye", "RIG_VIEW", "ARM_VIEW"]

#: Plot tabs of the calibration (all on the ``frame`` timeline, or static).
CALIBRATION_PLOTS = (
    ("TimeSeries", "/plots/per_view_rms", "per-view RMS (px)"),
    ("BarChart", "/plots/residuals/left", "residuals left (px)"),
    ("BarChart", "/plots/residuals/right", "residuals right (px)"),
    ("BarChart", "/plots/stage1_vs_stage2", "stage 2 − stage 1: fx fy cx cy (px), left | right"),
)
#: Plot tabs of the arm (all on the ``sim_time`` timeline).
ROBOT_PLOTS = (
    ("TimeSeries", "/plots/joints", "joints (rad)"),
    ("TimeSeries", "/plots/joints_commanded", "joints commanded (rad)"),
    # the values are guidance.cia402.DriveState's (statusword masks), named in the title
    ("TimeSeries", "/plots/drive_state",
     "drive states (CiA 402: 39 enabled, 35 on, 33 ready, 64 disabled, 7 quick stop, 8 fault)"),
    ("TimeSeries", "/plots/ik", "IK error (m)"),
    ("TimeSeries", "/plots/guidance", "tool-tip error (mm)"),
    ("TimeSeries", "/plots/tool_tip", "tracking (mm)"),
)


def default_blueprint(timeline: str | None = FRAME_TIMELINE, *, cameras: bool = True,
                      calibration: bool = True, robot: bool = True,
                      camera_views: tuple[str, ...] = ("left", "right"),
                      uncertainty_maps: tuple[str, ...] = (), extents: dict | None = None,
                      scene: tuple | None = None, times: dict | None = None):
    """The viewer layout of a recording: the 3-D world, the camera views, plots in tabs and
    the text log, opened on ``timeline``.

    Parameters
    ----------
    timeline : str or None
        Timeline the time panel shows when the file is opened (rerun would otherwise pick
        one itself, e.g. ``sim_time`` for the demo, where the camera images are not):
        ``frame`` (:data:`FRAME_TIMELINE`) when calibration images are recorded,
        ``sim_time`` (:data:`SIM_TIMELINE`) for the arm alone; rerun's own ``log_time``
        when everything is static but the text log; None leaves the choice to the viewer.
    cameras : bool
        The left and right camera views (images, detected and reprojected corners).
    calibration, robot : bool
        The plot tabs of :data:`CALIBRATION_PLOTS` and :data:`ROBOT_PLOTS`; the first tab
        is the first of the plots on ``timeline``.
    camera_views : tuple of str
        The cameras shown (``rig/{name}``) and their residual tabs: ``("camera",)`` for
        one camera (:func:`log_camera_calibration`).
    uncertainty_maps : tuple of str
        The cameras whose projection-uncertainty maps (``calibration/{name}/uncertainty``,
        :func:`log_uncertainty_maps`) are shown, in a row under the camera views.
    extents : dict, optional
        The plots' ranges (:attr:`rig.viz.recording.Recording.plot_extents`): each
        time-series legend is then placed where it covers no data
        (:func:`rig.viz.plot_legend.time_series_view`); :func:`default_layout` passes them.
    scene : (array (3,), array (3,)), optional
        World box of the cameras, boards and points (:attr:`Recording.scene_box`): without
        a robot the 3-D view looks at it from behind the rig, left and above, at a distance
        that shows it whole (:func:`scene_eye`); otherwise at the arm's workspace.
    times : dict, optional
        ``{timeline: (first, last)}`` of the plots (:attr:`Recording.plot_times`): the arm's
        plots all show the whole of ``sim_time``.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun.blueprint as rrb

    plots = tuple(spec for spec in CALIBRATION_PLOTS if not spec[1].startswith(
        "/plots/residuals/")) if camera_views != ("left", "right") else CALIBRATION_PLOTS
    plots += tuple(("BarChart", f"/plots/residuals/{c}", f"residuals {c} (px)")
                   for c in camera_views if camera_views != ("left", "right"))
    specs = (plots if calibration else ()) + (ROBOT_PLOTS if robot else ())
    if timeline == SIM_TIMELINE:  # the arm's plots first when the file opens on its time
        specs = tuple(sorted(specs, key=lambda v: v not in ROBOT_PLOTS))
    world = "world (robot base, Z up)" if robot else "world (left camera, Z up)"
    # the column's rows: cameras, maps, plot tabs, log; the tabs' height sizes the legends
    rows = [cameras, bool(uncertainty_maps), bool(specs), True]
    shares = [3, 2, 2, 1][-sum(rows):] if sum(rows) > 1 else None
    height = plot_height(shares[sum(rows[:2])] / sum(shares) if shares else 1.0)
    arm = (times or {}).get(SIM_TIMELINE)
    kinds = {"TimeSeries": lambda origin, name: time_series_view(
                 origin, name, extents, height,
                 arm if any(origin == o for _k, o, _n in ROBOT_PLOTS) else None),
             # one series each, or left | right in the cameras' colours, as the name says
             "BarChart": lambda origin, name: rrb.BarChartView(
                 origin=origin, name=name, plot_legend=rrb.PlotLegend(visible=False))}
    right = []
    if cameras:
        right.append(rrb.Horizontal(*(rrb.Spatial2DView(
            origin=f"/rig/{c}", name=c if c == "camera" else f"{c} camera")
            for c in camera_views)))
    if uncertainty_maps:
        right.append(rrb.Horizontal(*(rrb.Spatial2DView(
            origin=f"/calibration/{c}/uncertainty", name=f"{c}: projection 1σ")
            for c in uncertainty_maps)))
    if specs:
        right.append(rrb.Tabs(*(kinds[k](origin=o, name=n) for k, o, n in specs)))
    right.append(log_view())
    # Looking at the arm's workspace (robot) or at the boards in front of the rig.
    eye = scene_eye(scene, ARM_VIEW if robot else RIG_VIEW)
    return rrb.Blueprint(
        # the maps are images without a pinhole: kept out of the 3-D view (an error badge)
        rrb.Horizontal(rrb.Spatial3DView(origin="/", name=world, eye_controls=eye,
                                         contents=["+ /**", "- /calibration/**"]),
                       rrb.Vertical(*right, row_shares=shares),
                       column_shares=[1, 1] if cameras else [2, 1]),
        # The panels around the views start collapsed: the first screen is the views.
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
        collapse_panels=False,
    )


def log_view():
    """The text log: its time, level and text; the entity path (``/log/calibration``…, the
    row's source) is hidden, so that the text gets the width (it shows on selection)."""
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import TextLogColumn

    return rrb.TextLogView(origin="/log", name="log", columns=rrb.TextLogColumns(
        text_log_columns=[TextLogColumn("LogLevel"), TextLogColumn("Body"),
                          TextLogColumn("EntityPath", visible=False)]))


#: Where the 3-D view looks from, a direction from the scene's centre (world, Z up), and
#: the eye's place when nothing was logged: the rig's world (left camera, which looks along
#: +y) from behind the rig, left and above, obliquely, so that the image planes, facing −y,
#: hide little behind them; the arm's world (robot base, the arm reaching along +x) from its
#: side and above, the way a person stands beside a robot cell.
RIG_VIEW = ((-0.8, -0.9, 0.5), ((-0.45, -0.6, 0.45), (0.0, 0.4, 0.0)))
ARM_VIEW = ((-0.12, -0.89, 0.45), ((0.5, -3.0, 1.9), (0.85, -0.3, 0.55)))


def scene_eye(scene=None, view=RIG_VIEW):
    """The 3-D view's eye on a scene box: from ``view``'s direction (:data:`RIG_VIEW`,
    :data:`ARM_VIEW`), 1.3 box diagonals from the box's centre (1.1 for the arm: its box
    is its links' own); without a box, ``view``'s fixed eye."""
    import rerun.blueprint as rrb

    way, (position, target) = view
    if scene is None:
        return rrb.EyeControls3D(position=list(position), look_target=list(target),
                                 eye_up=[0, 0, 1])
    lo, hi = (np.asarray(v, float) for v in scene)
    centre = 0.5 * (lo + hi)
    size = max(float(np.linalg.norm(hi - lo)), 0.2)
    way = np.asarray(way, float) / np.linalg.norm(way)
    return rrb.EyeControls3D(position=centre + (1.1 if view is ARM_VIEW else 1.3) * size * way,
                             look_target=centre, eye_up=[0, 0, 1])


def default_layout(timeline: str | None = FRAME_TIMELINE, **kw):
    """:func:`default_blueprint` as a :class:`Recording` layout (``blueprint=``): built when
    the file is closed, from what was logged, so that no legend covers a line and the 3-D
    view shows the scene whole."""
    return lambda rec: default_blueprint(timeline, extents=rec.plot_extents,
                                         scene=rec.scene_box, times=rec.plot_times, **kw)
