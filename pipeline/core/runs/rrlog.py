"""Rerun logging shared by the stages: one explicit recording per ``.rrd`` file.

Long series go through ``send_columns`` (one call per entity, not one ``log``
per frame). Positions are logged in mm in the chest-plate (or lab) frame with
z up; times on a ``time`` timeline in seconds.

What a reader sees is kept the same across recordings: one colour per method
(:data:`METHOD_COLORS`) and per joint (:data:`JOINT_COLORS`), a 3D camera
that frames every point of the scene (:func:`framing_eye`), one plot per unit
and a time panel that plays the first trial (:func:`trial_blueprint`,
:func:`time_panel`). :func:`stored_components` reads a file's static values
and blueprint back.

The Rerun SDK is imported by the functions that use it, not with the module:
the runner imports this module on every start, and a warm run that links
cached recordings needs no SDK (whose import is slow).
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.core.io.files import atomic_path, disk_full_error, is_disk_full, link_or_copy
from pipeline.core.vocabulary.trials import TrialKey, key_label
from pipeline.core.vocabulary.types import FloatArray

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

log = logging.getLogger(__name__)

TIMELINE = "time"

RGB = tuple[int, int, int]

#: One colour per method (and per planned variant), the same in the 3D view, the plots and the legends.
#: The learned methods and baselines take matplotlib's ``tab10`` colours (the evaluate stage's figures take
#: this table too); the human is gold, which stands out on the viewer's dark theme and on its light one (a
#: browser that prefers light colours opens the web viewer light, where white would vanish).
METHOD_COLORS: dict[str, RGB] = {
    "human": (230, 171, 2),
    "fpca_closed_form": (255, 127, 14),
    "fpca_map": (214, 39, 40),
    "min_jerk": (31, 119, 180),
    "linear": (127, 127, 127),
    "promp": (44, 160, 44),
    "dmp": (140, 86, 75),
    "fpca_map_personal": (148, 103, 189),
    "human_repeat": (247, 182, 210),
    "human_others": (158, 218, 229),
    "penalty": (188, 189, 34),
    "exact": (23, 190, 207),
    "free": (190, 190, 190),
}

#: One colour per joint ``q1..q7``, the same in every panel of every recording (angles, speeds, true angles).
JOINT_COLORS: dict[str, RGB] = {
    "q1": (228, 26, 28), "q2": (55, 126, 184), "q3": (77, 175, 74), "q4": (152, 78, 163),
    "q5": (255, 127, 0), "q6": (255, 255, 51), "q7": (166, 86, 40),
}

#: Colours of marker clouds: measured arm markers, chest-plate markers, markers predicted by a model.
MARKER_COLORS: dict[str, RGB] = {"arm": (80, 160, 255), "chest": (120, 220, 120), "predicted": (255, 90, 90)}

#: Colour of a name in no palette (a method added later): violet, never one of the palette's.
OTHER_COLOR: RGB = (160, 90, 200)

#: Field of view (degrees) :func:`framing_eye` frames for, in every direction. The viewer's 3D camera has a
#: vertical field of 55 degrees; framing for 40 leaves a margin and keeps the scene in view horizontally too
#: in any panel at least about 0.7 times as wide as it is high.
FRAMING_FOV_DEG = 40.0

#: The one Rerun application id of every stage's recordings (no ``/``: Rerun would migrate it, with a warning).
APPLICATION_ID = "pipeline"

#: Folder, beside a recording, of its copies stamped with other runs' recording ids (one sub-folder per id).
STAMPED_DIR = ".stamped"

_run_recording_id: str | None = None


def method_color(method: str) -> RGB:
    """The colour of a method or planned variant (:data:`METHOD_COLORS`; :data:`OTHER_COLOR` for another name)."""
    return METHOD_COLORS.get(method, OTHER_COLOR)


def series_color(name: str) -> RGB | None:
    """The colour of a series named ``name``: a joint's (:data:`JOINT_COLORS`), a method's, or None (the viewer's)."""
    return JOINT_COLORS.get(name) or METHOD_COLORS.get(name)


def legend_markdown(title: str, colors: Mapping[str, Sequence[int]], notes: Mapping[str, str] | None = None) -> str:
    """A Markdown legend: one table row per name with its colour as hex and RGB (and an optional note).

    The viewer draws a ``TextDocument`` in a plain font, so the colour is spelled
    out; the 3D view labels each arm with its name as well.
    """
    rows = [f"### {title}", "", "| name | colour | RGB |" + (" note |" if notes else ""),
            "|---|---|---|" + ("---|" if notes else "")]
    for name, rgb in colors.items():
        r, g, b = (int(c) for c in rgb[:3])
        note = f" {(notes or {}).get(name, '')} |" if notes else ""
        rows.append(f"| {name} | #{r:02x}{g:02x}{b:02x} | {r}, {g}, {b} |{note}")
    return "\n".join(rows) + "\n"


def framing_eye(points_mm: FloatArray, direction: Sequence[float] = (0.35, -1.0, 0.45),
                fov_deg: float = FRAMING_FOV_DEG, margin: float = 1.15) -> tuple[FloatArray, FloatArray]:
    """A camera position and look target (mm, shape (3,) each) from which every point is in view.

    The camera looks at the centre of the points' bounding box from ``direction``
    (from the target towards the eye; default in front, to the right and above,
    z up), as close as it can while every point, its offset from the line of
    sight enlarged by ``margin``, stays in a cone of full angle ``fov_deg``.
    NaN points are ignored.

    Parameters
    ----------
    points_mm : array, shape (..., 3)
        Every point the view must show.

    Raises
    ------
    ValueError
        No finite point, or a zero ``direction``.
    """
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        raise ValueError("framing_eye: no finite point to frame")
    d = np.asarray(direction, dtype=float)
    if not np.linalg.norm(d) > 0:
        raise ValueError(f"framing_eye: direction {tuple(direction)} has no length")
    u = d / np.linalg.norm(d)
    target = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    r = pts - target
    along = r @ u  # towards the eye
    across = np.linalg.norm(r - along[:, None] * u, axis=1)
    # A point is in view when across <= tan(fov / 2) * (distance - along): the nearest such distance.
    distance = float(np.max(along + margin * across / np.tan(np.radians(fov_deg) / 2.0)))
    distance = max(distance, float(along.max()) + 1.0)  # never inside the scene (a single point: 1 mm away)
    return target + distance * u, target


def eye_controls(points_mm: FloatArray, **framing: Any) -> rrb.EyeControls3D:
    """The 3D view's camera framing ``points_mm`` (:func:`framing_eye`), orbiting the scene's centre, z up."""
    import rerun.blueprint as rrb

    position, target = framing_eye(points_mm, **framing)
    return rrb.EyeControls3D(kind="Orbital", position=position.tolist(), look_target=target.tolist(),
                             eye_up=[0.0, 0.0, 1.0])


def time_panel(start_s: float, end_s: float) -> rrb.TimePanel:
    """The time panel on the ``time`` timeline, playing ``[start_s, end_s]`` in a loop.

    The Rerun 0.41 blueprint cannot place the time cursor: a file opens with
    it at the start or, following, at the end of the timeline, where the
    trials laid end to end have all been cleared. Looping a selection turns
    following off, and a playing viewer sends the cursor back to the
    selection's start whenever it passes the selection's end, so the viewer
    plays the first trial over and over wherever the cursor started.
    """
    import rerun.blueprint as rrb
    from rerun import TimeInt

    return rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state="playing", loop_mode="selection",
                         time_selection=rrb.components.AbsoluteTimeRange(TimeInt(seconds=float(start_s)),
                                                                          TimeInt(seconds=float(end_s))))


def run_recording_id(outputs: Mapping[str, str], rerun: Mapping[str, Any]) -> str:
    """The recording id of every ``.rrd`` of a run: derived from what its files show.

    That is the output key of each stage the run selects (``{stage: key}``;
    the keys already name the settings, inputs and code) and the ``rerun``
    settings (which trials are logged). Runs of the same settings get the same
    id, so the recordings a warm run reuses from the cache already carry it;
    a run of other settings gets another id (and :func:`link_recording`
    stamps the reused files with it).
    """
    text = json.dumps({"outputs": dict(outputs), "rerun": dict(rerun)}, sort_keys=True, default=str)
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"pipeline-run:{text}"))


def set_run(recording_id: str | None) -> str | None:
    """Make every recording opened (or linked) from now on part of the recording ``recording_id``.

    None: one id per file name.

    The runner calls it once per run with :func:`run_recording_id`, so all
    stages' files open in the viewer as one recording. Returns the id.
    """
    global _run_recording_id
    _run_recording_id = recording_id
    return _run_recording_id


def current_recording_id() -> str | None:
    """The recording id set by :func:`set_run` (None outside a run)."""
    return _run_recording_id


def trial_entity(subject: int, task: int, rep: int, stage: str | None = None) -> str:
    """Entity path prefix of one trial, e.g. ``s01/t05/r1``, under ``<stage>/`` when given.

    All stages of a run write with one recording id, so the viewer merges their
    files: each stage logs under its own root so no two stages share an entity.
    """
    label = key_label(subject, task, rep)
    return f"{stage}/{label}" if stage else label


@contextmanager
def recording(path: str | Path, application_id: str = APPLICATION_ID,
              blueprint: rrb.Blueprint | None = None) -> Iterator[rr.RecordingStream]:
    """Open a recording that is saved to ``path`` when the block ends.

    The file is written under a temporary name and renamed when complete, so
    a crash never leaves a truncated ``.rrd`` behind; a full disk is a
    :class:`~pipeline.core.vocabulary.errors.DiskFullError` naming ``path``
    (:func:`pipeline.core.io.files.atomic_path`), a file writer that stops on
    any other error a :class:`RecordingWriterStopped` naming it, and a flush
    whose file stops growing for :data:`FLUSH_STALL_S` is given up the same
    way rather than waited on. The recording id is the
    run's (:func:`set_run`), so a run's files open as one recording; outside a
    run it is derived from the file name.

    Parameters
    ----------
    path : path
        Destination ``.rrd`` file.
    application_id : str
        Rerun application id (groups recordings in the viewer); every stage uses
        :data:`APPLICATION_ID`.
    blueprint : rerun.blueprint.Blueprint, optional
        Default layout the viewer opens on.
    """
    import rerun as rr
    path = Path(path)
    recording_id = _run_recording_id or str(uuid.uuid5(uuid.NAMESPACE_URL, path.name))
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    try:
        with atomic_path(path) as tmp:
            rec.save(tmp, default_blueprint=blueprint)
            rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            yield rec
            _flush(rec, tmp)
            rec.disconnect()
    except RuntimeError as exc:
        _raise_if_writer_failed(path, exc, rec)
        raise


#: Free bytes below which a file system counts as full when the file writer has stopped.
FULL_BELOW_BYTES = 1 << 20


#: How often (s) a flush that has not finished looks at the file system it writes to.
FLUSH_POLL_S = 1.0
#: A flush whose file has not grown for this long (s) has a stopped writer: it is given up.
FLUSH_STALL_S = 60.0


class RecordingWriterStopped(RuntimeError):
    """The SDK's file writer of a recording stopped on a write error other than a full disk."""


def _full(folder: Path) -> bool:
    """Whether the file system of ``folder`` has (almost) no space left."""
    try:
        usage = os.statvfs(folder)
    except OSError:
        return False
    return usage.f_bavail * usage.f_frsize < FULL_BELOW_BYTES


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return -1


def _flush(rec: rr.RecordingStream, tmp: Path) -> None:
    """Wait until everything logged to ``rec`` is in its file ``tmp``; a full disk raises a ``RuntimeError``.

    The SDK's file writer stops on a write error and its flush then waits for
    ever, so the flush waits in steps and looks at the file system between them:
    a full disk ends the wait at once, a file that has not grown for
    :data:`FLUSH_STALL_S` with :class:`RecordingWriterStopped`, as does a
    writer that reports it stopped (any other write error).
    """
    size, since = _size(tmp), time.monotonic()
    while True:
        try:
            rec.flush(timeout_sec=FLUSH_POLL_S)
            return
        except RuntimeError as exc:
            if _full(tmp.parent):
                raise
            if "timed out" not in str(exc):  # e.g. "File-writer thread shut down prematurely": no file named
                raise RecordingWriterStopped(f"the recording's file writer stopped: {exc}") from None
        now = _size(tmp)
        if now != size:
            size, since = now, time.monotonic()
        elif time.monotonic() - since >= FLUSH_STALL_S:
            raise RecordingWriterStopped(f"the recording's file writer stopped ({size} bytes written, none for "
                                         f"{FLUSH_STALL_S:.0f} s)")


def _raise_if_writer_failed(path: Path, exc: RuntimeError, rec: rr.RecordingStream) -> None:
    """Raise :class:`~pipeline.core.vocabulary.errors.DiskFullError` for ``path`` if the writer stopped on a full disk.

    The SDK's exception rarely carries the cause (ENOSPC is in a log line), so
    a failed write on a file system with (almost) no space left counts as a
    full disk; any other failure stays as it is, except a writer that stopped
    (:class:`RecordingWriterStopped`), which is re-raised naming ``path``. The
    stream of a stopped writer is not touched again, nor flushed at exit: the
    SDK waits for ever on it (nothing of the failed recording is kept anyway).
    """
    stopped = isinstance(exc, RecordingWriterStopped)
    full = is_disk_full(exc) or _full(path.parent)
    if not (full or stopped):
        return
    import rerun as rr

    rr.unregister_shutdown()
    # The stream's finaliser would flush the stopped writer (and wait for ever): its native stream is kept
    # here until the process ends, and the Python object gets a stand-in its finaliser leaves alone.
    _STOPPED.append(rec.to_native())
    rec.inner = _StoppedStream()  # type: ignore[assignment]
    if full:
        raise disk_full_error(path) from None
    raise RecordingWriterStopped(f"{path}: not written: {exc}") from None


class _StoppedStream:
    """Stand-in for a native stream whose writer stopped: ``RecordingStream.__del__`` skips the flush of a
    stream that says it belongs to a forked child."""

    def is_forked_child(self) -> bool:
        return True


#: Native recording streams whose file writer stopped (never flushed again).
_STOPPED: list[Any] = []


def _time_index(time_s: FloatArray) -> list[rr.TimeColumn]:
    import rerun as rr
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(time_s, dtype=float))]


def log_point_series(
    rec: rr.RecordingStream,
    entity: str,
    time_s: FloatArray,
    points_mm: FloatArray,
    *,
    radius_mm: float = 6.0,
    color: Sequence[int] | None = None,
) -> None:
    """Log a moving point cloud: ``points_mm`` of shape (n_frames, n_points, 3).

    NaN points (occluded markers) are dropped from their frame.
    """
    import rerun as rr
    points_mm = np.asarray(points_mm, dtype=float)
    visible = np.all(np.isfinite(points_mm), axis=-1)
    lengths = visible.sum(axis=1)
    flat = points_mm[visible]
    rec.send_columns(
        entity,
        indexes=_time_index(time_s),
        columns=rr.Points3D.columns(positions=flat).partition(lengths),
    )
    static: dict[str, Any] = {"radii": [radius_mm]}
    if color is not None:
        static["colors"] = [color]
    rec.log(entity, rr.Points3D.from_fields(**static), static=True)


def log_skeleton_series(
    rec: rr.RecordingStream,
    entity: str,
    time_s: FloatArray,
    chain_mm: FloatArray,
    *,
    radius_mm: float = 8.0,
    color: Sequence[int] = (230, 160, 60),
    label: str | None = None,
) -> None:
    """Log a moving kinematic chain as one line strip per frame.

    Parameters
    ----------
    chain_mm : array, shape (n_frames, n_points, 3)
        The chain's points in order (e.g. shoulder, elbow, wrist, hand).
    label : str, optional
        Text the 3D view shows beside the chain (e.g. the method's name).
    """
    import rerun as rr
    chain_mm = np.asarray(chain_mm, dtype=float)
    n = chain_mm.shape[0]
    rec.send_columns(
        entity,
        indexes=_time_index(time_s),
        columns=rr.LineStrips3D.columns(strips=list(chain_mm)).partition(np.ones(n, dtype=int)),
    )
    static: dict[str, Any] = {"radii": [radius_mm], "colors": [color]}
    if label is not None:
        static.update(labels=[label], show_labels=True)
    rec.log(entity, rr.LineStrips3D.from_fields(**static), static=True)


def log_scalar_series(
    rec: rr.RecordingStream,
    entity_prefix: str,
    time_s: FloatArray,
    values: FloatArray,
    names: Sequence[str],
    colors: Sequence[Sequence[int] | None] | None = None,
) -> None:
    """Log each column of ``values`` (shape (n_frames, k)) as a time series.

    Column ``j`` goes to ``{entity_prefix}/{names[j]}``, drawn in ``colors[j]``
    (default: :func:`series_color` of its name, so a joint or a method has one
    colour in every panel; None leaves it to the viewer); NaN samples are skipped.
    """
    import rerun as rr
    values = np.asarray(values, dtype=float)
    time_s = np.asarray(time_s, dtype=float)
    for j, name in enumerate(names):
        ok = np.isfinite(values[:, j])
        entity = f"{entity_prefix}/{name}"
        rec.send_columns(entity, indexes=_time_index(time_s[ok]), columns=rr.Scalars.columns(scalars=values[ok, j]))
        color = colors[j] if colors is not None else series_color(name)
        style: dict[str, Any] = {"names": [name]}
        if color is not None:
            style["colors"] = [tuple(color)]
        rec.log(entity, rr.SeriesLines(**style), static=True)


def select_trials(
    trials: Sequence[TrialKey], mode: str, sample_size: int
) -> list[TrialKey]:
    """Trials to log: all of them, or a deterministic spread-out sample.

    The sample takes ``sample_size`` trials spaced evenly through the sorted
    list, so it covers different subjects and tasks and does not depend on
    a random state.
    """
    ordered = sorted(trials)
    if mode == "all":
        return ordered
    if mode != "sample":
        raise ValueError(f"rerun.trials must be 'sample' or 'all', got {mode!r}")
    if sample_size <= 0 or not ordered:
        return []
    idx = np.unique(np.linspace(0, len(ordered) - 1, min(sample_size, len(ordered))).round().astype(int))
    return [ordered[i] for i in idx]


def recording_entities(path: str | Path) -> dict[str, int]:
    """Entity paths in a ``.rrd`` file and their time-indexed row counts (reads it back).

    An entity logged only statically counts 0 rows; its name is still listed.
    """
    from rerun.chunk import RrdReader

    summary = str(RrdReader(str(path)).store().summary())
    entities: dict[str, int] = {}
    for line in summary.splitlines():
        match = re.match(r"^(\S+) rows=(\d+) static=(\w+)", line.strip())
        if match:
            rows = 0 if match.group(3) == "True" else int(match.group(2))
            entities[match.group(1)] = entities.get(match.group(1), 0) + rows
    return entities


def stored_components(path: str | Path, store: str = "recording") -> dict[str, dict[str, Any]]:
    """What a ``.rrd`` file holds outside its time series: entity path -> component -> last logged value.

    ``store="recording"``: the static rows of the recording (colours, labels,
    series names, text documents); ``"blueprint"``: every row of its default
    blueprint (view names, origins, contents queries, the camera, the time
    panel). Colours come packed as ``0xRRGGBBAA`` integers (:func:`unpack_rgb`).
    """
    from rerun.chunk import RrdReader

    if store not in ("recording", "blueprint"):
        raise ValueError(f"store must be 'recording' or 'blueprint', got {store!r}")
    reader = RrdReader(str(path))
    if store == "blueprint":
        blueprints = reader.blueprints()
        if not blueprints:
            return {}
        chunks = reader.stream(store=blueprints[0])
    else:
        chunks = reader.stream()
    out: dict[str, dict[str, Any]] = {}
    for chunk in chunks:
        if store == "recording" and not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        values = out.setdefault(chunk.entity_path, {})
        for name, column in zip(batch.schema.names, batch.columns, strict=True):
            if ":" in name and len(column):
                values[name] = column[len(column) - 1].as_py()
    return out


def unpack_rgb(packed: int) -> RGB:
    """``(r, g, b)`` of a colour stored as ``0xRRGGBBAA``."""
    return (packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF


def recording_stamp(path: str | Path) -> tuple[str, str] | None:
    """``(application_id, recording_id)`` of the one recording store in a ``.rrd`` file (None: it holds none).

    Reads the file's store list only, not its chunks.
    """
    from rerun.chunk import RrdReader

    stores = RrdReader(str(path)).recordings()
    if len(stores) > 1:
        raise ValueError(f"{path}: holds {len(stores)} recordings; a pipeline recording holds one")
    return (stores[0].application_id, stores[0].recording_id) if stores else None


def _stored_blueprint(chunks: Any) -> rrb.Blueprint:
    """A blueprint read back from a file: its chunks re-sent as they are.

    The file's default layout, for :func:`restamp`.

    ``chunks`` is a ``rerun.chunk.LazyChunkStream`` of the file's blueprint
    store. The class is made here because its base class is the SDK's, which
    this module imports only when it logs.
    """
    import rerun.blueprint as rrb

    class StoredBlueprint(rrb.Blueprint):
        def _log_to_stream(self, stream: rr.RecordingStream) -> None:
            stream.send_chunks(chunks)

    return StoredBlueprint()


def restamp(source: str | Path, destination: str | Path, recording_id: str,
            application_id: str = APPLICATION_ID) -> Path:
    """Write ``source``'s recording to ``destination`` under another recording id and application id.

    Every chunk of the recording store is re-sent unchanged (same chunks,
    entities and rows; no recording properties added) and the file's
    blueprint store, if any, becomes the new file's default blueprint again.
    ``source`` is only read (it may be hard-linked elsewhere); ``destination``
    is written under a temporary name and renamed when complete.

    Returns
    -------
    Path
        ``destination``.
    """
    import rerun as rr
    from rerun.chunk import RrdReader

    source, destination = Path(source), Path(destination)
    reader = RrdReader(str(source))
    n_recordings = len(reader.recordings())
    if n_recordings != 1:
        raise ValueError(f"{source}: holds {n_recordings} recordings; restamp copies exactly one")
    blueprints = reader.blueprints()
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    blueprint = _stored_blueprint(reader.stream(store=blueprints[0])) if blueprints else None
    try:
        with atomic_path(destination) as tmp:
            rec.save(tmp, default_blueprint=blueprint)
            rec.send_chunks(reader.stream())
            _flush(rec, tmp)
            rec.disconnect()
    except RuntimeError as exc:
        _raise_if_writer_failed(destination, exc, rec)
        raise
    return destination


def link_recording(source: str | Path, destination: str | Path) -> None:
    """Put the recording ``source`` into a run's folder as ``destination``, with the run's recording and application id.

    A file that already carries them (this run wrote it, or an earlier run of
    the same settings did: :func:`run_recording_id`) is hard-linked
    (:func:`pipeline.core.io.files.link_or_copy`). Another one, e.g. a cached
    stage's recording made by a run of other settings, is stamped with them
    (:func:`restamp`) into ``<source folder>/.stamped/<recording id>/`` and
    linked from there, so later runs of these settings link it at no cost;
    ``source`` itself is never changed (other run folders link it). Where that
    folder cannot be written the stamped copy goes straight to
    ``destination``. Outside a run (:func:`set_run` not called) the file is
    linked as it is; an unreadable one too, with a warning.
    """
    source, destination = Path(source), Path(destination)
    rid = _run_recording_id
    try:
        stamp = recording_stamp(source) if rid is not None else None
    except (RuntimeError, OSError, ValueError) as exc:
        log.warning("rerun: %s cannot be read back (%s); linked as it is, with its own recording id", source, exc)
        stamp = None
    if rid is None or stamp is None or stamp == (APPLICATION_ID, rid):
        link_or_copy(source, destination)
        return
    stamped = source.parent / STAMPED_DIR / rid / source.name
    if not stamped.exists():
        try:
            restamp(source, stamped, rid)
        except OSError:  # a read-only cache: this run's copy only
            restamp(source, destination, rid)
            return
    link_or_copy(stamped, destination)


def trial_blueprint(
    root: str = "/",
    *,
    trials: Sequence[str] = (),
    panels: Mapping[str, str] | None = None,
    first_span_s: tuple[float, float] | None = None,
    scene_mm: FloatArray | None = None,
    scene_name: str = "markers and skeleton (mm)",
) -> rrb.Blueprint:
    """Default layout of trials logged by :func:`log_trial`: the 3D scene beside one plot per unit.

    Parameters
    ----------
    root : str
        Entity path the 3D view shows (``/``: everything).
    trials : sequence of str
        Entity prefixes of the logged trials (:func:`trial_entity`, as given to
        :func:`log_trial`); each plot shows the series of every trial.
    panels : mapping of str to str
        Plot title (with its unit, e.g. ``"joint angles (rad)"``) to the series
        name under each trial (a ``series`` key of :func:`log_trial`, e.g.
        ``"joints"``). Series of different units go to different panels, so no
        axis mixes them. None or empty: the 3D view alone.
    first_span_s : (float, float), optional
        Times (s) of the first trial on the timeline: the time panel plays it in
        a loop (:func:`time_panel`).
    scene_mm : array, shape (..., 3), optional
        Points the 3D camera must frame (:func:`eye_controls`); None leaves the
        viewer's default camera.
    scene_name : str
        Title of the 3D view.
    """
    import rerun.blueprint as rrb

    eye = eye_controls(scene_mm) if scene_mm is not None and np.isfinite(scene_mm).any() else None
    scene = rrb.Spatial3DView(name=scene_name, origin=root, eye_controls=eye)
    plots = [rrb.TimeSeriesView(name=title, origin="/", contents=[f"+ /{t.strip('/')}/{series}/**" for t in trials])
             for title, series in (panels or {}).items() if trials]
    layout = rrb.Horizontal(scene, rrb.Vertical(*plots), column_shares=[3, 2]) if plots else scene
    parts: list[Any] = [layout]
    if first_span_s is not None:
        parts.append(time_panel(*first_span_s))
    return rrb.Blueprint(*parts, collapse_panels=True)


def log_trial(
    rec: rr.RecordingStream,
    entity: str,
    offset_s: float,
    time_s: FloatArray,
    *,
    markers_mm: dict[str, FloatArray] | None = None,
    skeleton_mm: dict[str, FloatArray] | None = None,
    series: dict[str, tuple[FloatArray, Sequence[str]]] | None = None,
    gap_s: float = 1.0,
) -> float:
    """Log one trial on the shared ``time`` timeline, starting at ``offset_s``.

    Trials are laid end to end (with ``gap_s`` between them) and each is
    cleared when it ends, so the 3D view shows one trial at a time.

    Parameters
    ----------
    entity : str
        Trial prefix, e.g. :func:`trial_entity`.
    markers_mm : dict of str to array, shape (n, m, 3)
        Point clouds, logged under ``{entity}/markers/{name}``.
    skeleton_mm : dict of str to array, shape (n, k, 3)
        Chains, logged under ``{entity}/{name}``.
    series : dict of str to (array (n, j), names)
        Time series, logged under ``{entity}/{name}/{column}``.

    Returns
    -------
    float
        The offset at which the next trial should start.
    """
    import rerun as rr
    t = offset_s + np.asarray(time_s, dtype=float)
    for name, points in (markers_mm or {}).items():
        log_point_series(rec, f"{entity}/markers/{name}", t, points, color=MARKER_COLORS.get(name))
    for name, chain in (skeleton_mm or {}).items():
        log_skeleton_series(rec, f"{entity}/{name}", t, chain, label=name)
    for name, (values, columns) in (series or {}).items():
        log_scalar_series(rec, f"{entity}/{name}", t, values, columns)
    end = float(t[-1]) + 1.0 / max(len(t), 1)
    rec.set_time(TIMELINE, duration=end)
    for name in list(markers_mm or {}):
        rec.log(f"{entity}/markers/{name}", rr.Clear(recursive=False))
    for name in list(skeleton_mm or {}):
        rec.log(f"{entity}/{name}", rr.Clear(recursive=False))
    return end + gap_s
