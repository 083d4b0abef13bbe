"""Import recorded UE-ADL Vicon trials into the raw dataset layout.

``shared/data/ue_adl`` (see its README) holds Vicon Nexus "Trajectories" CSV
exports: line 1 ``Trajectories``, line 2 the frame rate, line 3
``Subject:Marker`` names (one every third column from the third), line 4
``Frame,Sub Frame,X,Y,Z,...``, line 5 units, data from line 6, an empty cell
for an occluded sample. This module turns the right-arm trials into
``data/raw/<name>/markers.parquet`` (the same long format as the synthetic
data, lab frame, mm, NaN where occluded) and the static calibration trials
into ``static.parquet``.

The marker set is not the Phase Space one: skin-marker clusters (upper arm
``RUAR1-4``, forearm ``RLAR1-4``, hand ``RHAN1-4``, plus fingertip, finger
base and thumb) and no chest plate: the trunk reference markers are the
sternum marker and both acromion clusters (``STRN``, ``LSHO1-4``,
``RSHO1-4``). The manifest says so (``marker_model: ue_adl_clusters``); a stage
that needs a marker model for this set stops with a clear message until one
is plugged in.

Recorded tasks map to the paper's closest tasks (Table 5): forward reaching
``F`` -> 9 (pointing straight ahead), reaching across ``A`` -> 18 (to the left
of the table), drinking ``D`` -> 12, combing hair ``C`` -> 17 (hand over the
head). Trials 1-5 are the repetitions.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.core.trials import TrialKey
from pipeline.core.types import FloatArray
from pipeline.core.errors import ConfigError, DataError
from pipeline.core.cluster_model import UE_ADL_RIGHT

# The marker set's names live with its marker model; the importer also keeps the finger markers.
MARKER_MODEL = UE_ADL_RIGHT.name
ARM_MARKERS = (*UE_ADL_RIGHT.arm_markers, "RFTP", "RFB", "RTHUM")
TRUNK_MARKERS = UE_ADL_RIGHT.trunk_markers
LANDMARKS = UE_ADL_RIGHT.landmarks
#: Recorded task letter -> (paper task id, description).
TASK_MAP = {
    "F": (9, "forward reaching (UE-ADL F)"),
    "A": (18, "reaching across (UE-ADL A)"),
    "D": (12, "drinking (UE-ADL D)"),
    "C": (17, "combing hair (UE-ADL C)"),
}
PAPER_TO_LETTER = {task: letter for letter, (task, _) in TASK_MAP.items()}
SIDE = "R"
MAX_REPS = 5


@dataclass(frozen=True)
class RecordedTrial:
    """Markers of one recorded trial, lab frame, mm.

    Attributes
    ----------
    rate_hz : float
    markers_mm : array, shape (n_frames, n_markers, 3)
        NaN where occluded.
    marker_names : tuple of str
    """

    path: Path
    rate_hz: float
    markers_mm: FloatArray
    marker_names: tuple[str, ...]

    def select(self, names: tuple[str, ...]) -> FloatArray:
        index = {n: i for i, n in enumerate(self.marker_names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise DataError(f"{self.path}: no marker(s) {missing}")
        return self.markers_mm[:, [index[n] for n in names]]


def read_vicon_trajectories(path: Path) -> RecordedTrial:
    """Read a Vicon Nexus "Trajectories" CSV export (see the module docstring)."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            head = [f.readline().rstrip("\r\n") for _ in range(5)]
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc}") from exc
    if head[0].split(",")[0].strip() != "Trajectories":
        raise DataError(f"{path}: line 1 should read 'Trajectories', got {head[0][:40]!r}")
    try:
        rate = float(head[1].split(",")[0])
    except ValueError:
        raise DataError(f"{path}: line 2 should hold the frame rate, got {head[1][:40]!r}") from None
    cells = head[2].split(",")
    names = [c.split(":")[-1] for c in cells[2::3] if c]
    if not names or any(cells[2 + 3 * i] == "" for i in range(len(names))):
        raise DataError(f"{path}: line 3 should name a marker every third column from the third")
    data = pd.read_csv(path, skiprows=5, header=None, encoding="utf-8-sig")
    expected = 2 + 3 * len(names)
    if data.shape[1] < expected:
        raise DataError(f"{path}: {data.shape[1]} columns, expected {expected} for {len(names)} markers")
    try:
        xyz = data.iloc[:, 2:expected].to_numpy(dtype=float)
    except ValueError as exc:
        raise DataError(f"{path}: non-numeric marker coordinates ({exc})") from exc
    frames = data.iloc[:, 0].to_numpy()
    if not np.array_equal(frames, np.arange(frames[0], frames[0] + len(frames))):
        raise DataError(f"{path}: frame numbers are not consecutive")
    return RecordedTrial(path=path, rate_hz=rate, markers_mm=xyz.reshape(len(data), len(names), 3),
                         marker_names=tuple(names))


TRIAL_FILE = re.compile(r"^ADL(\d{3})([ACDF])([LR])(\d)\.csv$")


def trial_files(folder: Path) -> dict[TrialKey, Path]:
    """Right-arm trial files keyed by (subject, paper task, rep)."""
    out = {}
    for path in sorted(folder.glob("ADL*/ADL*.csv")):
        m = TRIAL_FILE.match(path.name)
        if m and m.group(3) == SIDE:
            out[TrialKey(int(m.group(1)), TASK_MAP[m.group(2)][0], int(m.group(4)))] = path
    return out


def check_selection(folder: Path, subjects: list[int], tasks: list[int], reps: int) -> dict[TrialKey, Path]:
    """The files of the selection; ConfigError naming what the folder lacks."""
    if not folder.is_dir():
        raise ConfigError(f"dataset.source=ue_adl: no recorded data folder {folder} (paths.shared)")
    unknown = [t for t in tasks if t not in PAPER_TO_LETTER]
    if unknown:
        raise ConfigError(
            f"dataset.tasks {unknown} have no UE-ADL recording; recorded tasks are "
            + ", ".join(f"{t} ({d})" for t, d in sorted(TASK_MAP.values()))
        )
    if not 1 <= reps <= MAX_REPS:
        raise ConfigError(f"dataset.reps={reps}: UE-ADL has trials 1-{MAX_REPS}")
    files = trial_files(folder)
    wanted = [(s, t, r) for s in subjects for t in tasks for r in range(1, reps + 1)]
    absent = [k for k in wanted if k not in files]
    if absent:
        have = sorted({k[0] for k in files})
        raise ConfigError(f"{folder} lacks trial(s) {absent[:5]} (participants present: {have})")
    return {k: files[k] for k in wanted}


def static_file(folder: Path, subject: int) -> Path:
    return folder / f"ADL{subject:03d}" / f"ADL{subject:03d}_static.csv"
