"""Import recorded UE-ADL Vicon trials into the raw dataset layout.

``shared/data/ue_adl`` (see its README) holds Vicon Nexus "Trajectories" CSV
exports, ``ADL<participant><task><side><trial>.csv`` and
``ADL<participant>_static.csv``. A ``.c3d`` file (or a wide CSV) under the same
name may stand in for any of them: :func:`~pipeline.stages.synth.recordings.read_recording`
tells the format from the content, and a trial present both as ``.csv`` and as
``.c3d`` is an error naming both. This module turns the right-arm trials into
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
from pathlib import Path

from pipeline.core.trials import TrialKey
from pipeline.core.errors import ConfigError, DataError
from pipeline.core.cluster_model import UE_ADL_RIGHT
from pipeline.stages.synth.recordings import RecordedTrial, read_recording, read_vicon_trajectories

__all__ = ["RecordedTrial", "read_recording", "read_vicon_trajectories", "trial_files", "check_selection",
           "static_file"]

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


TRIAL_FILE = re.compile(r"^ADL(\d{3})([ACDF])([LR])(\d)\.(csv|c3d)$")
#: File extensions a recording may have, in the order they are named in errors.
EXTENSIONS = (".csv", ".c3d")


def _one_of(paths: list[Path]) -> Path:
    """The one existing file among the same name's ``.csv`` / ``.c3d``; DataError naming both if both exist."""
    paths = sorted(paths, key=lambda p: EXTENSIONS.index(p.suffix))
    if len(paths) > 1:
        raise DataError(f"both {paths[0]} and {paths[1]} exist for one trial: keep one")
    return paths[0]


def trial_files(folder: Path) -> dict[TrialKey, Path]:
    """Right-arm trial files (``.csv`` or ``.c3d``) keyed by (subject, paper task, rep)."""
    found: dict[TrialKey, list[Path]] = {}
    for path in sorted(folder.glob("ADL*/ADL*.*")):
        m = TRIAL_FILE.match(path.name)
        if m and m.group(3) == SIDE:
            found.setdefault(TrialKey(int(m.group(1)), TASK_MAP[m.group(2)][0], int(m.group(4))), []).append(path)
    return {key: _one_of(paths) for key, paths in found.items()}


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
    for s in subjects:
        static_file(folder, s)  # a static trial both as .csv and .c3d stops here, before any work
    return {k: files[k] for k in wanted}


def static_file(folder: Path, subject: int) -> Path:
    """The subject's static trial, ``ADLnnn_static.csv`` or ``.c3d`` (the ``.csv`` name if neither exists)."""
    stem = folder / f"ADL{subject:03d}" / f"ADL{subject:03d}_static"
    present = [stem.with_suffix(ext) for ext in EXTENSIONS if stem.with_suffix(ext).exists()]
    return _one_of(present) if present else stem.with_suffix(".csv")
