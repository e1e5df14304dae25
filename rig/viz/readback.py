"""Reading an ``.rrd`` file back, per entity and component, as numpy arrays (for tests).

Built on ``rr.chunk.RrdReader`` of rerun-sdk 0.41.0: ``stream()`` reads the chunks of one
store (it works with and without footer), ``store()`` refuses a file without footer
(:func:`has_footer`).  A file written by :class:`rig.viz.recording.Recording` holds one
recording store and, when a blueprint was given, one blueprint store (the viewer layout),
read with :func:`read_blueprint`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr


class ComponentRows(list):
    """The rows logged for one component of one entity, in logging order.

    A list of numpy arrays (one per ``log`` call: the batch of instances, e.g. (N, 3) for
    Points3D positions, (1, 9) for a column-major Mat3x3).  ``times`` maps each timeline to
    an array aligned with the rows (``frame``: index, ``sim_time``: seconds, ``log_time``:
    seconds since the epoch; NaN where the row is not on that timeline, e.g. static rows).
    """

    def __init__(self):
        super().__init__()
        self.times: dict[str, list[float]] = {}
        self.static: list[bool] = []

    @property
    def latest(self) -> np.ndarray:
        return self[-1]


class EntityComponents(dict):
    """``{component: ComponentRows}``; component names as rerun stores them,
    e.g. ``"Pinhole:image_from_camera"``."""


class RecordingContents(dict):
    """``{entity_path: EntityComponents}``; keys are rerun's paths (``"/rig/left"``), looked
    up with or without the leading slash."""

    def _key(self, key):
        if isinstance(key, str) and not key.startswith("/"):
            return "/" + key
        return key

    def __getitem__(self, key):
        return super().__getitem__(self._key(key))

    def __contains__(self, key):
        return super().__contains__(self._key(key))

    def get(self, key, default=None):
        return super().get(self._key(key), default)


def _row_to_numpy(value) -> np.ndarray:
    """One list-array cell (the batch of a component in one row) as numpy."""
    import pyarrow as pa

    if value is None:
        return np.array([])
    typ = value.type
    if pa.types.is_fixed_size_list(typ):
        flat = value.flatten()
        if pa.types.is_fixed_size_list(flat.type):  # e.g. fixed lists of fixed lists
            return np.asarray(flat.to_pylist(), dtype=object)
        arr = flat.to_numpy(zero_copy_only=False)
        return arr.reshape(len(value), typ.list_size)
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        items = [_row_to_numpy(v.values) if v.is_valid else np.array([]) for v in value]
        out = np.empty(len(items), dtype=object)
        out[:] = items
        return out
    if pa.types.is_timestamp(typ) or pa.types.is_duration(typ):
        return value.cast(pa.int64()).to_numpy(zero_copy_only=False)
    if pa.types.is_struct(typ) and {"shape", "buffer"} <= {f.name for f in typ}:
        # TensorData (BarChart values, Tensor): one array per instance, reshaped.
        tensors = []
        for d in value.to_pylist():
            buf = d["buffer"]
            buf = next(iter(buf.values())) if isinstance(buf, dict) else buf
            tensors.append(np.asarray(buf).reshape(d["shape"]))
        return np.stack(tensors) if tensors else np.array([])
    if pa.types.is_struct(typ) or pa.types.is_union(typ) or pa.types.is_dictionary(typ):
        return np.asarray(value.to_pylist(), dtype=object)
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        return np.asarray(value.to_pylist(), dtype=object)
    try:
        return value.to_numpy(zero_copy_only=False)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, NotImplementedError):
        return np.asarray(value.to_pylist(), dtype=object)


def _time_values(col) -> np.ndarray:
    import pyarrow as pa

    typ = col.type
    if pa.types.is_timestamp(typ) or pa.types.is_duration(typ):
        ns = col.cast(pa.int64()).to_numpy(zero_copy_only=False).astype(float)
        return ns * 1e-9
    return col.to_numpy(zero_copy_only=False).astype(float)


def _store_rows(reader, store) -> dict[str, dict[str, list]]:
    """``{entity: {component: [(row_id, value, {timeline: time}, static), ...]}}``."""
    import pyarrow as pa

    collected: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        row_ids = None
        data_cols = []
        timelines = {}
        for i, field in enumerate(batch.schema):
            kind = (field.metadata or {}).get(b"rerun:kind", b"").decode()
            if kind == "control":
                row_ids = [bytes(b) for b in batch.column(i).to_pylist()]
            elif kind == "index":
                timelines[field.name] = _time_values(batch.column(i))
            elif kind == "data":
                data_cols.append((field.name, batch.column(i)))
        if row_ids is None:
            row_ids = [b""] * batch.num_rows
        ent = collected.setdefault(chunk.entity_path, {})
        for name, col in data_cols:
            rows = ent.setdefault(name, [])
            for r in range(batch.num_rows):
                cell = col[r]
                if not cell.is_valid:
                    continue
                vals = cell.values if isinstance(cell, pa.ListScalar) else pa.array([cell.as_py()])
                times = {tl: float(v[r]) for tl, v in timelines.items()}
                rows.append((row_ids[r], _row_to_numpy(vals), times, chunk.is_static))
    return collected


def _contents(collected: dict[str, dict[str, list]]) -> RecordingContents:
    """Rows sorted by row id (logging order), times aligned per timeline (NaN: not on it)."""
    out = RecordingContents()
    for ent, comps in collected.items():
        ec = EntityComponents()
        for name, rows in comps.items():
            rows.sort(key=lambda x: x[0])
            cr = ComponentRows()
            tls = sorted({tl for _r, _v, times, _s in rows for tl in times})
            cr.times = {tl: [] for tl in tls}
            for _rid, v, times, st in rows:
                cr.append(v)
                cr.static.append(st)
                for tl in tls:
                    cr.times[tl].append(times.get(tl, np.nan))
            cr.times = {tl: np.asarray(v, dtype=float) for tl, v in cr.times.items()}
            ec[name] = cr
        out[ent] = ec
    return out


def read_recording(path) -> RecordingContents:
    """Everything logged to an ``.rrd`` file, per entity path and component, as numpy arrays.

    Reads the file's (first) recording store.  Returns ``{entity_path: {component:
    ComponentRows}}``: rows in logging order (sorted by row id), each row one numpy array;
    see :class:`ComponentRows`.  Values are as stored (float32, Mat3x3 column-major, 2D
    positions shifted by :data:`rig.viz.recording.PIXEL_OFFSET`).
    """
    return _contents(_store_rows(rr.chunk.RrdReader(str(path)), None))


def read_blueprint(path) -> RecordingContents:
    """The viewer layout stored in an ``.rrd`` file (its blueprint store), like
    :func:`read_recording`: entities ``/viewport``, ``/container/{id}``, ``/view/{id}``
    (``ViewBlueprint:*``), ``/view/{id}/ViewContents``, ``/time_panel``…, rows on the
    ``blueprint`` timeline.

    Raises
    ------
    ValueError
        The file holds no blueprint (it was written without one).
    """
    reader = rr.chunk.RrdReader(str(path))
    stores = reader.blueprints()
    if not stores:
        raise ValueError(f"{path} holds no blueprint (write it with Recording(blueprint=...))")
    return _contents(_store_rows(reader, stores[-1]))  # the last sent: the one shown


def blueprint_views(blueprint: RecordingContents) -> dict[str, dict]:
    """``{display name: {"class", "origin", "contents", "path"}}`` of a blueprint's views.

    ``class`` is rerun's view class (``"3D"``, ``"2D"``, ``"TimeSeries"``, ``"TextLog"``…),
    ``contents`` the entity-path filter lines (``"+ $origin/**"``, ``"- /registration/**"``).
    """
    views = {}
    for ent, comps in blueprint.items():
        if not ent.startswith("/view/") or "ViewBlueprint:class_identifier" not in comps:
            continue
        name = comps.get("ViewBlueprint:display_name")
        query = blueprint.get(f"{ent}/ViewContents", {}).get("ViewContents:query")
        views[str(name.latest[0]) if name else ent] = {
            "class": str(comps["ViewBlueprint:class_identifier"].latest[0]),
            "origin": str(comps["ViewBlueprint:space_origin"].latest[0]),
            "contents": [str(q) for q in query.latest] if query else [],
            "path": ent,
        }
    return views


#: Archetypes that draw in 2-D (image space): in a 3-D view they need a Pinhole ancestor,
#: otherwise rerun 0.41 flags the view ("2D visualizers require a pinhole ancestor to be
#: shown in a 3D view").
_ARCHETYPES_2D = ("Image", "Points2D", "Arrows2D", "LineStrips2D", "Boxes2D", "DepthImage")


@dataclass
class FirstScreen:
    """What the viewer shows when an ``.rrd`` file is opened with its stored blueprint.

    Attributes
    ----------
    timeline : str or None
        The time panel's timeline (None: the blueprint leaves the choice to the viewer).
    views : dict
        :func:`blueprint_views` of the layout.
    shown : dict of str to list of str
        Per view name, the entities under its origin that have data on ``timeline``
        (or static data): those the view can draw.
    labels_3d : list of str
        The labels drawn in the 3-D views (``show_labels`` not False).
    log_entries : int
        ``TextLog`` rows on ``timeline`` under the text-log views' origins.
    unprojected_2d : list of str
        2-D entities (images, 2-D points…) under a 3-D view's origin with no ``Pinhole`` on
        their path: each puts an error badge on the view.
    """

    timeline: str | None
    views: dict
    shown: dict
    labels_3d: list
    log_entries: int
    unprojected_2d: list


def _under(entity: str, origin: str) -> bool:
    origin = "/" + origin.strip("/")
    return origin == "/" or entity == origin or entity.startswith(origin + "/")


def _in_view(entity: str, view: dict) -> bool:
    """Under the view's origin and not taken out by one of its ``- /path/**`` lines."""
    if not _under(entity, view["origin"]):
        return False
    for q in view.get("contents", []):
        q = q.strip()
        if q.startswith("-"):
            pat = q[1:].strip().replace("$origin", view["origin"].rstrip("/"))
            if pat.endswith("/**") and _under(entity, pat[:-3] or "/") or entity == pat:
                return False
    return True


def _on_timeline(comps: EntityComponents, timeline: str | None) -> bool:
    for rows in comps.values():
        if any(rows.static) or (timeline in rows.times and
                                np.any(np.isfinite(rows.times[timeline]))):
            return True
    return False


def first_screen(path) -> FirstScreen:
    """The first screen of ``path`` (recording and stored blueprint), see :class:`FirstScreen`.

    Entities are matched to a view by its origin, less its contents' ``- /path/**`` lines
    (the layouts of :mod:`rig.viz.stages` use ``$origin/**`` and such exclusions only).
    """
    data = read_recording(path)
    blueprint = read_blueprint(path)
    panel = blueprint.get("/time_panel", {}).get("TimePanelBlueprint:timeline")
    timeline = str(panel.latest[0]) if panel else None
    views = blueprint_views(blueprint)
    shown = {name: sorted(e for e, comps in data.items()
                          if _in_view(e, v) and _on_timeline(comps, timeline))
             for name, v in views.items()}
    views_3d = [v for v in views.values() if v["class"] == "3D"]
    origins_log = [v["origin"] for v in views.values() if v["class"] == "TextLog"]
    pinholes = [e for e, comps in data.items() if "Pinhole:image_from_camera" in comps]
    labels, unprojected, entries = [], [], 0
    for ent, comps in data.items():
        in_3d = any(_in_view(ent, v) for v in views_3d)
        for name, rows in comps.items():
            arch, _, field = name.partition(":")
            if in_3d and field == "labels" and arch not in _ARCHETYPES_2D:
                hidden = comps.get(f"{arch}:show_labels")
                if not (hidden and not bool(hidden.latest[0])):
                    labels.extend(str(v) for v in rows.latest)
            if in_3d and arch in _ARCHETYPES_2D and not any(_under(ent, p) for p in pinholes):
                unprojected.append(ent)
        text = comps.get("TextLog:text")
        if text is not None and any(_under(ent, o) for o in origins_log) and timeline:
            entries += int(np.sum(np.isfinite(text.times.get(timeline, []))))
    return FirstScreen(timeline, views, shown, labels, entries, sorted(set(unprojected)))


def has_footer(path) -> bool:
    """True if the ``.rrd`` has its footer/manifest (``RrdReader.store()`` opens it)."""
    try:
        rr.chunk.RrdReader(str(path)).store()
    except Exception:  # noqa: BLE001 - any failure means "not a complete file"
        return False
    return True


__all__ = [
    "ComponentRows",
    "EntityComponents",
    "FirstScreen",
    "RecordingContents",
    "blueprint_views",
    "first_screen",
    "has_footer",
    "read_blueprint",
    "read_recording",
]
