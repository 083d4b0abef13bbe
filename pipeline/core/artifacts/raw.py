"""The raw marker dataset on disk (``data/raw/<name>/<key>/``) and how to read it.

Each dataset is a keyed output of the synth stage (:mod:`pipeline.core.runs.store`):
``data/raw/<name>/<key>/``, the key a hash of the synth stage's settings
(subjects, tasks, reps, seed, generator settings; for recorded data the
marker set and each selected file's path, size and content hash), its format
version and code; other settings under the same name give another key, and
both datasets are kept. ``data/raw/<name>/latest`` (:data:`LATEST`) is a link to
the newest key; the dataset a run used is in its ``outputs.json`` (``synth``).

Layout of a keyed folder, written by the synth stage (or the recorded-data importer); marker
positions are in the project's frame (z up), recordings turned into it by the marker set's ``lab``:

* ``manifest.json``: what the dataset holds (source, subjects, tasks, reps,
  rate, marker names, the settings that generated it); for recorded data
  also the marker set (``marker_set``), the lab's axes and each subject's
  trunk tilt from up (``lab``), and, where a still window of the trials
  stood in for a static trial or checked the axes, that window per subject
  (``still_windows``: ``file``, ``first_frame``, ``n_frames``, ``length_s``,
  ``max_speed_mm_s``), and what each imported file's header said
  (``recordings``, keyed by the file's path under ``dataset.recorded_dir``
  as ``settings.files`` is: ``format``, ``rate_hz``, ``units``, ``n_frames``,
  and a TRC's ``OrigDataRate``, ``OrigDataStartFrame``, ``OrigNumFrames`` as
  written);
* ``markers.parquet``: long format, schema :data:`MARKERS`,
  lab frame turned z up, mm, NaN where occluded; every frame has one row per marker, rows
  ordered by subject, task, rep, frame and marker (manifest order), one or more
  row groups per subject;
* ``static.parquet`` (recorded data): each subject's static calibration
  trial (task 0, rep 0), same schema, or, for a cluster marker set without
  static trials, the stillest window of its trials;
* ``truth/joints.parquet`` and ``truth/subjects.parquet``: ground truth of a
  synthetic dataset. No stage reads ``truth/``; tests and evaluations do.

* ``output.json``: what made it (key, settings, format version, code), written
  last (a complete keyed folder, :data:`pipeline.core.runs.store.OUTPUT_FILE`);
* ``c3d/``, ``trc/`` (``synth.export=c3d``, ``trc``): the trials as C3D or TRC
  files, added beside the data.

The dataset's own ``manifest.json`` is its manifest (format :data:`FORMAT`,
trial and frame counts, the settings that made it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline.core.artifacts.manifest import Manifest, write_manifest
from pipeline.core.io.files import read_json, read_table
from pipeline.core.markers.models import PARAM_NAMES
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import DataError, MissingInputError
from pipeline.core.vocabulary.trials import TRIAL_FIELDS, TrialKey, key_columns
from pipeline.core.vocabulary.types import FloatArray

MANIFEST = "manifest.json"
MARKERS_FILE = "markers.parquet"
STATIC_FILE = "static.parquet"  # static calibration trials of a recorded dataset (task 0, rep 0)
TRUTH_DIR = "truth"
FORMAT = "pipeline-raw/1"
PRODUCER = "synth"
TRUTH_JOINTS_FILE = "joints.parquet"
TRUTH_SUBJECTS_FILE = "subjects.parquet"
#: The alias of a dataset name's newest keyed dataset, ``data/raw/<name>/latest``.
LATEST = "latest"


def dataset_lock(dataset_dir: Path) -> Path:
    """``data/raw/.<name>.lock``: the lock file of the datasets named ``<name>``.

    Held while an old layout is moved aside and while a dataset is exported.
    """
    return dataset_dir.parent / f".{dataset_dir.name}.lock"


def holds_unkeyed_dataset(dataset_dir: Path) -> bool:
    """``data/raw/<name>/`` holds a dataset of the layout before keyed folders (its files directly, no key)."""
    return (dataset_dir / MANIFEST).is_file() or (dataset_dir / MARKERS_FILE).is_file()


#: Raw markers, long format: one row per (trial, frame, marker); NaN where occluded.
MARKERS = pa.schema(
    TRIAL_FIELDS
    + [
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("time_s", pa.float64(), nullable=False),
        pa.field("marker", pa.dictionary(pa.int8(), pa.string()), nullable=False),
        # float32: resolution under 0.2 um at 2 m, far below any camera's noise.
        pa.field("x_mm", pa.float32()),
        pa.field("y_mm", pa.float32()),
        pa.field("z_mm", pa.float32()),
    ]
)

#: True (synth) or identified joint angles, one row per (trial, frame).
TRUTH_JOINTS = pa.schema(
    TRIAL_FIELDS
    + [pa.field("frame", pa.int32(), nullable=False), pa.field("time_s", pa.float64(), nullable=False)]
    + [pa.field(q, pa.float64()) for q in JOINT_COLUMNS]
)

#: One row per subject: the 14 model parameters (units in the names).
SUBJECT_PARAMS = pa.schema(
    [pa.field("subject", pa.int16(), nullable=False)] + [pa.field(p, pa.float64()) for p in PARAM_NAMES]
)


@dataclass(frozen=True)
class Trial:
    """One trial's markers as arrays.

    Attributes
    ----------
    subject, task, rep : int
        Trial key.
    time_s : array, shape (n_frames,)
        Sample times.
    markers_mm : array, shape (n_frames, n_markers, 3)
        Marker positions in the lab frame, NaN where occluded, markers in the
        order of :attr:`marker_names`.
    marker_names : tuple of str
    """

    subject: int
    task: int
    rep: int
    time_s: FloatArray
    markers_mm: FloatArray
    marker_names: tuple[str, ...]

    @property
    def key(self) -> TrialKey:
        return TrialKey(self.subject, self.task, self.rep)

    def select(self, names: tuple[str, ...] | list[str]) -> FloatArray:
        """Markers ``names`` only, shape (n_frames, len(names), 3)."""
        index = {n: i for i, n in enumerate(self.marker_names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise DataError(f"trial {self.key}: no marker(s) {missing}; it has {list(self.marker_names)}")
        return self.markers_mm[:, [index[n] for n in names]]


def markers_table(keys: Sequence[Sequence[int]], time_s: Sequence[FloatArray], markers_mm: Sequence[FloatArray],
                  marker_names: Sequence[str]) -> pa.Table:
    """Long-format marker rows of some trials (schema :data:`MARKERS`), frame by frame in ``marker_names`` order.

    Parameters
    ----------
    keys : sequence of (subject, task, rep)
    time_s : sequence of arrays, shape (n_i,)
    markers_mm : sequence of arrays, shape (n_i, m, 3)
        Lab frame, NaN where occluded; stored as float32 (under 0.2 um at 2 m).
    marker_names : sequence of str, length m
    """
    m = len(marker_names)
    frames = np.array([len(t) for t in time_s])
    xyz = np.concatenate([np.asarray(x).reshape(-1, 3) for x in markers_mm]).astype(np.float32)
    marker = pa.DictionaryArray.from_arrays(
        pa.array(np.tile(np.arange(m, dtype=np.int8), int(frames.sum()))), pa.array(list(marker_names))
    )
    return pa.table(
        {
            **key_columns(keys, repeat=frames * m),
            "frame": np.concatenate([np.repeat(np.arange(n, dtype=np.int32), m) for n in frames]),
            "time_s": np.concatenate([np.repeat(t, m) for t in time_s]),
            "marker": marker,
            "x_mm": xyz[:, 0],
            "y_mm": xyz[:, 1],
            "z_mm": xyz[:, 2],
        },
        schema=MARKERS,
    )


def truth_joints_table(keys: Sequence[Sequence[int]], time_s: Sequence[FloatArray],
                       q_rad: Sequence[FloatArray]) -> pa.Table:
    """True joint angles of some trials (schema :data:`TRUTH_JOINTS`); ``q_rad`` arrays of shape (n_i, 7)."""
    frames = np.array([len(t) for t in time_s])
    q = np.concatenate(q_rad)
    columns = {
        **key_columns(keys, repeat=frames),
        "frame": np.concatenate([np.arange(n, dtype=np.int32) for n in frames]),
        "time_s": np.concatenate(time_s),
        **{name: q[:, j] for j, name in enumerate(JOINT_COLUMNS)},
    }
    return pa.table(columns, schema=TRUTH_JOINTS)


def read_manifest(raw_dir: Path) -> dict[str, Any]:
    """The dataset's manifest; names the synth stage if the dataset is absent."""
    path = raw_dir / MANIFEST
    if not path.exists():
        raise MissingInputError(f"no dataset at {raw_dir} (missing {MANIFEST}); "
                                "run `python -m pipeline +stage=synth` first")
    manifest: dict[str, Any] = read_json(path)
    if manifest.get("format") != FORMAT:
        raise DataError(f"{path}: unknown dataset format {manifest.get('format')!r} (expected {FORMAT!r})")
    return manifest


def read_subject_trials(
    raw_dir: Path, subject: int, tasks: list[int] | tuple[int, ...] | None = None
) -> list[Trial]:
    """All trials of one subject (optionally only some tasks), as arrays.

    Parameters
    ----------
    raw_dir : Path
        The dataset's folder, ``data/raw/<dataset name>/<key>``.
    subject : int
    tasks : list of int, optional
        Restrict to these task ids.

    Returns
    -------
    list of Trial
        Sorted by (task, rep).
    """
    manifest = read_manifest(raw_dir)
    names = tuple(manifest["arm_markers"]) + tuple(manifest["chest_markers"])
    path = raw_dir / MARKERS_FILE
    filters: list[tuple[str, str, Any]] = [("subject", "=", subject)]
    if tasks is not None:
        filters.append(("task", "in", list(tasks)))
    table = read_table(path, filters=filters, producer="synth")
    return trials_from_table(table, names, where=str(path))


def trials_from_table(table: pa.Table, marker_names: tuple[str, ...], where: str = "markers") -> list[Trial]:
    """Split a long-format marker table into per-trial arrays.

    Rows must hold every marker of every frame in ``marker_names`` order
    (the layout the synth stage writes); anything else is a :class:`DataError`
    naming the trial.
    """
    m = len(marker_names)
    if table.num_rows == 0:
        return []
    subject = table["subject"].to_numpy()
    task = table["task"].to_numpy()
    rep = table["rep"].to_numpy()
    key = subject.astype(np.int64) * 1_000_000 + task.astype(np.int64) * 1_000 + rep.astype(np.int64)
    boundaries = np.flatnonzero(np.diff(key)) + 1
    starts = np.concatenate([[0], boundaries])
    stops = np.concatenate([boundaries, [len(key)]])
    xyz = np.stack(
        [table[c].to_numpy(zero_copy_only=False).astype(np.float64) for c in ("x_mm", "y_mm", "z_mm")], axis=-1
    )
    time_s = table["time_s"].to_numpy()
    marker_col = table["marker"]
    if pa.types.is_dictionary(marker_col.type) and marker_col.null_count == 0:
        # Compare dictionary codes, not one Python string per row (comparing
        # strings would dominate the read): the expected names map to their codes.
        encoded = (marker_col.unify_dictionaries().combine_chunks() if isinstance(marker_col, pa.ChunkedArray)
                   else marker_col)
        lookup = {name: i for i, name in enumerate(encoded.dictionary.to_pylist())}
        markers = encoded.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        pattern = np.array([lookup.get(name, -1) for name in marker_names], dtype=np.int64)
    else:
        if pa.types.is_dictionary(marker_col.type):
            marker_col = marker_col.cast(pa.string())
        markers = np.asarray(marker_col.to_numpy(zero_copy_only=False))
        pattern = np.asarray(marker_names, dtype=object)
    trials = []
    for a, b in zip(starts, stops, strict=True):
        k = (int(subject[a]), int(task[a]), int(rep[a]))
        if (b - a) % m:
            raise DataError(f"{where}: trial {k} has {b - a} rows, not a whole number of frames of {m} markers")
        n = (b - a) // m
        expected = np.tile(pattern, n)
        if not np.array_equal(markers[a:b], expected):
            raise DataError(f"{where}: trial {k} rows are not ordered frame by frame in marker order {marker_names}")
        trials.append(
            Trial(
                subject=k[0], task=k[1], rep=k[2],
                time_s=time_s[a:b:m].copy(),
                markers_mm=xyz[a:b].reshape(n, m, 3),
                marker_names=marker_names,
            )
        )
    order = sorted(range(len(trials)), key=lambda i: trials[i].key)
    return [trials[i] for i in order]


def read_truth_joints(raw_dir: Path) -> pa.Table:
    """True joint angles of a synthetic dataset (for tests and evaluation only)."""
    return read_table(raw_dir / TRUTH_DIR / TRUTH_JOINTS_FILE, producer="synth")


def read_truth_subjects(raw_dir: Path) -> pa.Table:
    """True 14 model parameters per subject (for tests and evaluation only)."""
    return read_table(raw_dir / TRUTH_DIR / TRUTH_SUBJECTS_FILE, producer="synth")


def trial_keys(table: pa.Table) -> list[TrialKey]:
    """Distinct (subject, task, rep) keys of a table, sorted."""
    keys = pc.unique(
        pc.add(
            pc.add(pc.multiply(pc.cast(table["subject"], pa.int64()), 1_000_000),
                   pc.multiply(pc.cast(table["task"], pa.int64()), 1_000)),
            pc.cast(table["rep"], pa.int64()),
        )
    ).to_numpy()
    return sorted(TrialKey(int(k // 1_000_000), int(k // 1_000 % 1_000), int(k % 1_000)) for k in keys)


#: The dataset's Parquet files, each with a ``<file>.manifest.json`` (:func:`write_file_manifests`).
PARQUET_FILES = (MARKERS_FILE, STATIC_FILE, f"{TRUTH_DIR}/{TRUTH_JOINTS_FILE}", f"{TRUTH_DIR}/{TRUTH_SUBJECTS_FILE}")


def write_file_manifests(folder: Path) -> None:
    """A manifest beside each Parquet file of the dataset in ``folder`` (its row count, from the file's footer).

    So a cached raw dataset is checked as every stage output is
    (:func:`pipeline.core.artifacts.manifest.verify_folder`): a truncated or
    missing file makes the runner regenerate the dataset instead of reading it.
    """
    import pyarrow.parquet as pq

    for name in PARQUET_FILES:
        path = folder / name
        if path.exists():
            write_manifest(path, Manifest(artifact="raw", format_version=1, producer=PRODUCER,
                                          rows=int(pq.ParquetFile(path).metadata.num_rows)))
