"""Time-series views whose legend hides no data: the y range leaves room for it.

rerun 0.41 draws a time-series legend inside the plot, in one corner
(``rerun.blueprint.PlotLegend(corner=…, visible=…)``; it has no collapsed state), one row per
series, hidden series included.  Its auto-scaled y range puts the data's extremes at the
plot's top and bottom edges, so a legend in any corner covers some line (the joints' legend
covered joint 3 at −3.5 rad).  :func:`time_series_view` therefore

- hides the legend of a view with one series (the view's name says what it is);
- otherwise puts it top right and sets the y range so that the data stay below the band
  the legend takes: :func:`legend_range`, from the values each plot entity received
  (:attr:`rig.viz.recording.Recording.plot_extents`);
- hides it when that band would take more than :data:`MAX_SHARE` of the plot (the names
  then show on hover): a legend never covers a line.

Heights are in UI points; the band is sized for the plot's height in a 1600×1000 window
(:func:`plot_height`; the screenshots' size, below the viewer's default): a larger window
leaves room to spare.
"""

from __future__ import annotations

__all__ = ["LEGEND_ROW", "legend_range", "legend_share", "plot_height", "series_under",
           "time_axis", "time_series_view"]

#: Height of one legend row and of the legend's margins with some clearance (UI points;
#: measured on rerun 0.41's screenshots: six rows take 138 points, 4 points below the top).
LEGEND_ROW = 23.0
LEGEND_MARGIN = 20.0
#: Height of the layouts' right-hand column in a 1600×1000 window (less the menu and time
#: bars) and what a plot tab loses to its tab bar and time axis (UI points).
COLUMN_HEIGHT = 950.0
PLOT_CHROME = 48.0
#: Largest share of the plot's height given to the legend.
MAX_SHARE = 0.7
#: Margin below the lowest value, as a share of the values' span.
BOTTOM_PAD = 0.05


def series_under(extents: dict, origin: str) -> list[tuple[int, float, float]]:
    """``(series, lowest, highest)`` of the plot entities at or under ``origin``.

    ``extents``: ``{"/entity/path": (series, lowest, highest)}`` (values as logged)."""
    root = "/" + origin.strip("/")
    return [v for path, v in sorted(extents.items())
            if path == root or path.startswith(root + "/")]


def plot_height(share: float) -> float:
    """Height (UI points) of the plot in a tab that takes ``share`` of the column."""
    return max(COLUMN_HEIGHT * share - PLOT_CHROME, 60.0)


def legend_share(rows: int, height: float) -> float:
    """Share of a plot ``height`` UI points tall that a legend of ``rows`` rows takes."""
    return (rows * LEGEND_ROW + LEGEND_MARGIN) / height


def legend_range(rows: int, lowest: float, highest: float,
                 height: float = 260.0) -> tuple[float, float]:
    """The y range ``(bottom, top)`` that keeps the values of ``[lowest, highest]`` below a
    legend of ``rows`` rows in the top corners of a plot ``height`` UI points tall.

    The legend takes the top share ``s = (rows · LEGEND_ROW + LEGEND_MARGIN) / height``
    (:func:`legend_share`, at most :data:`MAX_SHARE`) of the height; the data fill the rest, from
    ``bottom = lowest − BOTTOM_PAD · span`` to ``highest``:
    ``top = highest + (highest − bottom) · s / (1 − s)``.
    """
    span = highest - lowest
    if not span > 0:  # a constant series: a unit band around it
        span = max(abs(highest), 1.0)
        lowest, highest = lowest - 0.5 * span, highest + 0.5 * span
    share = min(MAX_SHARE, legend_share(rows, height))
    bottom = lowest - BOTTOM_PAD * span
    return float(bottom), float(highest + (highest - bottom) * share / (1.0 - share))


def time_axis(seconds: tuple[float, float] | None):
    """The x axis over ``seconds`` (first, last) of ``sim_time`` (None: rerun's own, the
    view's data): every tab of the arm then shows one window, and a plot of a few events
    (one IK error per move) is not zoomed onto a single point."""
    import rerun as rr
    import rerun.blueprint as rrb

    if seconds is None or not seconds[1] > seconds[0]:
        return None
    return rrb.TimeAxis(view_range=rr.TimeRange(
        start=rr.TimeRangeBoundary.absolute(seconds=float(seconds[0])),
        end=rr.TimeRangeBoundary.absolute(seconds=float(seconds[1]))))


def time_series_view(origin: str, name: str, extents: dict | None = None,
                     height: float = 260.0, seconds: tuple[float, float] | None = None):
    """A ``rerun.blueprint.TimeSeriesView`` of ``origin`` whose legend covers no data in a
    plot ``height`` UI points tall (see the module's docstring), over ``seconds`` of
    ``sim_time`` when given (:func:`time_axis`); ``extents`` None (the data unknown):
    rerun's defaults."""
    import rerun.blueprint as rrb

    if extents is None:
        return rrb.TimeSeriesView(origin=origin, name=name)
    series = series_under(extents, origin)
    rows = sum(n for n, _lo, _hi in series)
    axis_x = time_axis(seconds)
    if rows <= 1 or legend_share(rows, height) > MAX_SHARE:
        return rrb.TimeSeriesView(origin=origin, name=name, axis_x=axis_x,
                                  plot_legend=rrb.PlotLegend(visible=False))
    lowest = min(lo for _n, lo, _hi in series)
    highest = max(hi for _n, _lo, hi in series)
    return rrb.TimeSeriesView(
        origin=origin, name=name, axis_x=axis_x,
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=True),
        axis_y=rrb.ScalarAxis(range=legend_range(rows, lowest, highest, height)))
