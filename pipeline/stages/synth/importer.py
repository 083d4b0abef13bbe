"""Which recordings a recorded dataset imports: the files of ``dataset.recorded_dir`` read through a marker-set file.

The marker-set file (:mod:`pipeline.core.markers.markerset`, ``conf/markerset/*.yaml``)
says how a file name maps to a trial (``files.trial``, ``files.static``,
``files.keep``, ``files.ignore``) and which recorded task is which task (the paper's or the lab's own)
(``tasks``). This module finds the files under the folder (searched
recursively; every ``.csv`` / ``.c3d`` / ``.trc`` file is considered, whatever its case),
checks the selection against them at start-up, and checks that every selected
file holds the labels the marker set names. The format of each file comes from
its content (:func:`~pipeline.stages.synth.formats.read_recording`), so a
``.c3d`` or a ``.trc`` may stand in for a ``.csv`` under the same name; two
files for one trial are an error naming both.

The selection is the trials that exist: every recorded trial within
``dataset.subjects``, ``dataset.tasks`` and ``dataset.reps`` (filters), each
combination of them without a recording reported (:attr:`RecordedSelection.missing`,
logged and stored in the raw manifest), not an error. A user who names trials
(``dataset.trials``, ``[subject, task, rep]`` each) imports exactly those, and a
named trial without a recording is an error naming it.

Errors, each naming the file(s) and the key at fault:

- the folder does not exist (``dataset.recorded_dir``);
- a selected task is not in the task map, no recording has the repetition
  ``dataset.reps`` asks for, a subject has no trial, a trial ``dataset.trials``
  names is outside the filters or not recorded;
- files that match no pattern (listed, with the patterns);
- a static trial missing for a subject (cluster models are built from it,
  where the marker set has ``files.static``);
- labels the marker set names that no recording has (listed against the
  marker-set file), or that some files lack (listed per file).

While the stage imports (:func:`pipeline.stages.synth.writer.write_recorded_dataset`),
each subject's still posture is checked against the marker set's ``lab.up``
(:func:`check_lab_axes`); without ``files.static`` the posture is the
stillest window of the subject's trials (:func:`still_posture`), which a
cluster model is then built from. Both stop the import with a
:class:`~pipeline.core.vocabulary.errors.DataError` naming the subject, what
was measured and the key to change.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.config.dataset import PostureConfig
from pipeline.core.markers.lab_axes import StillWindow, nearest_axis, stillest_window, tilt_deg
from pipeline.core.markers.markerset import LANDMARK_ROLES, RECORDING_SUFFIXES, MarkerSet, TrialFile
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.synth.formats import read_labels

#: At most this many file names in one error message.
LISTED = 10


@dataclass(frozen=True)
class RecordedFiles:
    """The recordings of a folder, by what their names say.

    Attributes
    ----------
    trials : dict of TrialKey to Path
        Movement trials, keyed by (subject, task id, rep).
    statics : dict of int to Path
        Static trials, keyed by subject.
    """

    trials: dict[TrialKey, Path]
    statics: dict[int, Path]


@dataclass(frozen=True)
class RecordedSelection:
    """The files a selection imports, in import order (subject, task, rep), and the subjects' static trials.

    Attributes
    ----------
    missing : tuple of TrialKey
        The combinations of ``dataset.subjects x tasks x reps`` that no file records (none when
        ``dataset.trials`` names the trials), in the same order.
    """

    trials: dict[TrialKey, Path]
    statics: dict[int, Path]
    missing: tuple[TrialKey, ...] = ()


def _listing(paths: list[Path], folder: Path) -> str:
    names = [str(p.relative_to(folder)) for p in paths[:LISTED]]
    more = f" and {len(paths) - LISTED} more" if len(paths) > LISTED else ""
    return ", ".join(names) + more


def _patterns(mset: MarkerSet) -> str:
    text = f"files.trial {mset.files.trial.pattern!r}"
    if mset.files.static is not None:
        text += f", files.static {mset.files.static.pattern!r}"
    return text


def find_recordings(folder: Path, mset: MarkerSet) -> RecordedFiles:
    """Every recording under ``folder``, classified by the marker set's file patterns.

    Raises
    ------
    ConfigError
        Listing the files that match no pattern, or whose name does not work
        (e.g. a task label missing from the task map).
    DataError
        Naming both files when two are the same trial (e.g. ``.csv`` and ``.c3d``).
    """
    found: dict[TrialFile, list[Path]] = defaultdict(list)
    unmatched: list[Path] = []
    unusable: list[tuple[Path, str]] = []
    for path in sorted(p for p in folder.rglob("*") if p.suffix.lower() in RECORDING_SUFFIXES and p.is_file()):
        parsed = mset.parse_name(path.name)
        if parsed is None:
            unmatched.append(path)
        elif isinstance(parsed, str):
            if parsed != "skipped":
                unusable.append((path, parsed))
        else:
            found[parsed].append(path)
    if unusable:
        path, why = unusable[0]
        raise ConfigError(f"{mset.source}: {len(unusable)} file(s) under {folder} cannot be imported: "
                          f"{_listing([p for p, _ in unusable], folder)} ({path.name}: {why})")
    if unmatched:
        raise ConfigError(
            f"{mset.source}: {len(unmatched)} file(s) under dataset.recorded_dir={folder} match no file pattern "
            f"({_patterns(mset)}; files.ignore for files that are not recordings): {_listing(unmatched, folder)}"
        )
    for which, paths in found.items():
        if len(paths) > 1:
            paths.sort(key=lambda p: (RECORDING_SUFFIXES.index(p.suffix.lower()), str(p)))
            what = f"subject {which.subject}'s static trial" if which.task == 0 else f"trial {tuple(which.key)}"
            raise DataError(f"both {paths[0]} and {paths[1]} are {what}: keep one")
    trials = {w.key: p[0] for w, p in found.items() if w.task != 0}
    statics = {w.subject: p[0] for w, p in found.items() if w.task == 0}
    return RecordedFiles(trials=trials, statics=statics)


def _keys(keys: list[TrialKey] | tuple[TrialKey, ...], limit: int = LISTED) -> str:
    """``(1, 12, 3), (2, 101, 1) and 4 more`` for messages."""
    more = f" and {len(keys) - limit} more" if len(keys) > limit else ""
    return ", ".join(str(tuple(k)) for k in keys[:limit]) + more


def check_selection(folder: Path, mset: MarkerSet, subjects: list[int], tasks: list[int], reps: int,
                    named: list[tuple[int, int, int]] | None = None) -> RecordedSelection:
    """The files of the selection; ConfigError naming what the folder or the marker set lacks.

    Parameters
    ----------
    subjects, tasks : list of int
        ``dataset.subjects`` and ``dataset.tasks`` (the import follows their order).
    reps : int
        ``dataset.reps``: repetitions 1..reps.
    named : list of (subject, task, rep), optional
        ``dataset.trials``: import exactly these (each within the filters above, each recorded).
        None or empty: every recorded trial within the filters, the others reported as missing.
    """
    if not folder.is_dir():
        raise ConfigError(f"dataset.recorded_dir={folder}: no such folder (the folder of the recordings)")
    unknown = [t for t in tasks if t not in mset.task_table]
    if unknown:
        raise ConfigError(
            f"dataset.tasks {unknown} have no recording in the task map of {mset.source}; its tasks are "
            + ", ".join(f"{m.task} ({m.label})" for m in sorted(mset.tasks.values(), key=lambda m: m.task))
        )
    files = find_recordings(folder, mset)
    if not files.trials:
        raise ConfigError(f"dataset.recorded_dir={folder}: no recording matches files.trial "
                          f"{mset.files.trial.pattern!r} of {mset.source}")
    present_reps = sorted({k.rep for k in files.trials})
    if reps > max(present_reps):
        raise ConfigError(f"dataset.reps={reps}: the recordings in {folder} have repetitions (trials) "
                          f"{present_reps[0]}-{present_reps[-1]}")
    grid = [TrialKey(s, t, r) for s in subjects for t in tasks for r in range(1, reps + 1)]
    missing: tuple[TrialKey, ...] = ()
    if named:
        chosen = {TrialKey(*map(int, k)) for k in named}
        outside = sorted(chosen - set(grid))
        if outside:
            raise ConfigError(f"dataset.trials names trial(s) {_keys(outside)} (subject, task, rep) outside "
                              f"dataset.subjects={subjects}, dataset.tasks={tasks} and dataset.reps={reps}")
        absent = sorted(k for k in chosen if k not in files.trials)
        if absent:
            raise ConfigError(f"dataset.trials names trial(s) {_keys(absent)} (subject, task, rep) that "
                              f"dataset.recorded_dir={folder} does not record (no file matching files.trial "
                              f"{mset.files.trial.pattern!r} of {mset.source})")
        wanted = [k for k in grid if k in chosen]
    else:
        wanted = [k for k in grid if k in files.trials]
        missing = tuple(k for k in grid if k not in files.trials)
    lonely = [s for s in subjects if not any(k.subject == s for k in wanted)]
    if lonely:
        have = sorted({k.subject for k in files.trials})
        which = "dataset.trials names none of their trials" if named else (
            f"no recording within dataset.tasks={tasks} and dataset.reps={reps}")
        raise ConfigError(f"subject(s) {lonely} of dataset.subjects have no trial under dataset.recorded_dir={folder}: "
                          f"{which} (subjects with recordings: {have})")
    statics = {s: files.statics[s] for s in subjects if s in files.statics}
    if mset.needs_static and mset.files.static is not None:
        lacking = [s for s in subjects if s not in statics]
        if lacking:
            raise ConfigError(
                f"no static trial for subject(s) {lacking} under dataset.recorded_dir={folder}: the cluster model of "
                f"{mset.source} is built from each subject's static trial, a file matching files.static "
                f"{mset.files.static.pattern!r} (static trials found for subjects {sorted(files.statics)})"
            )
    return RecordedSelection(trials={k: files.trials[k] for k in wanted}, statics=statics, missing=missing)


def check_labels(selection: RecordedSelection, mset: MarkerSet) -> None:
    """Every selected file must hold every label the marker set names (read from the files' headers).

    Raises
    ------
    ConfigError
        Listing, against the marker-set file's keys, the labels that no selected recording has
        (a label misspelt in the marker-set file).
    DataError
        Listing the files that lack labels the others have, and which.
    """
    needs = [(p, trial_labels(mset)) for p in selection.trials.values()]
    needs += [(p, mset.static_markers) for p in selection.statics.values()]
    lacking: list[tuple[Path, list[str]]] = []
    seen: set[str] = set()
    for path, names in needs:
        labels = set(read_labels(path))
        seen |= labels
        missing = [n for n in names if n not in labels]
        if missing:
            lacking.append((path, missing))
    if not lacking:
        return
    nowhere = [n for n in mset.static_markers if n not in seen]
    if nowhere:
        example = lacking[0][0]
        raise ConfigError(f"{mset.source} names label(s) that no selected recording has: "
                          f"{mset.describe_missing(nowhere)} (e.g. {example} has {sorted(read_labels(example))[:30]})")
    listing = "; ".join(f"{p}: {mset.describe_missing(m)}" for p, m in lacking[:LISTED])
    raise DataError(f"{len(lacking)} recording(s) lack label(s) that {mset.source} names: {listing}"
                    + (f" and {len(lacking) - LISTED} more" if len(lacking) > LISTED else ""))


# --- the still posture and the lab's axes -----------------------------------------------------------------------


def trial_labels(mset: MarkerSet) -> tuple[str, ...]:
    """The labels every movement trial must hold: the raw dataset's, and the landmarks too where a cluster
    model is built from a window of the trials (no ``files.static``)."""
    return mset.static_markers if posture_from_trials(mset) else mset.trial_markers


def posture_from_trials(mset: MarkerSet) -> bool:
    """Whether a cluster model is built from the stillest window of each subject's trials (no ``files.static``)."""
    return mset.needs_static and mset.files.static is None


def window_labels(mset: MarkerSet) -> tuple[str, ...]:
    """The markers a still window needs visible (and still): a cluster model's markers, trunk and landmarks where
    the model is built from it, else the trunk's (whose orientation the lab-axis check reads). Extra markers
    (e.g. fingers) may be missing."""
    if posture_from_trials(mset):
        landmarks = (mset.landmarks[r] for r in LANDMARK_ROLES if r in mset.landmarks)
        return tuple(dict.fromkeys((*mset.model_markers, *mset.trunk_markers, *landmarks)))
    return mset.trunk_markers


@dataclass(frozen=True)
class StillPosture:
    """The stillest window of one subject's trials.

    Attributes
    ----------
    path : Path
        The trial it is in.
    window : StillWindow
        Its first frame, length and fastest marker speed (mm/s).
    rate_hz : float
    markers_mm : array, shape (window.n_frames, len(names), 3)
        The window's markers, project frame.
    names : tuple of str
        The markers kept: every static-trial marker for a cluster model (``static.parquet``), else the trunk's.
    """

    path: Path
    window: StillWindow
    rate_hz: float
    markers_mm: np.ndarray
    names: tuple[str, ...]

    def record(self, folder: Path) -> dict[str, object]:
        """The window as the raw manifest stores it (``still_windows``)."""
        return {"file": self.path.relative_to(folder).as_posix(), "first_frame": self.window.first_frame,
                "n_frames": self.window.n_frames, "length_s": self.window.n_frames / self.rate_hz,
                "max_speed_mm_s": self.window.max_speed_mm_s}


def still_posture(best: StillPosture | None, path: Path, rate_hz: float, needed_mm: np.ndarray, kept_mm: np.ndarray,
                  names: tuple[str, ...], posture: PostureConfig) -> StillPosture | None:
    """The stiller of ``best`` and the stillest window of one more trial; a tie keeps ``best`` (the earlier trial).

    ``needed_mm`` (n, k, 3) are the trial's :func:`window_labels` markers, which must be visible and still;
    ``kept_mm`` (n, len(names), 3) the markers the window keeps.
    """
    n_frames = max(2, int(round(posture.window_s * rate_hz)))
    window = stillest_window(needed_mm, rate_hz, n_frames)
    if window is None or (best is not None and best.window.max_speed_mm_s <= window.max_speed_mm_s):
        return best
    a = window.first_frame
    return StillPosture(path, window, rate_hz, kept_mm[a:a + n_frames].copy(), names)


def check_still(subject: int, found: StillPosture | None, mset: MarkerSet, posture: PostureConfig) -> StillPosture:
    """The subject's stillest window, which must exist and, for a cluster model, be still enough.

    Raises
    ------
    DataError
        Naming the subject, the stillest motion found and ``dataset.posture.max_speed_mm_s`` (or, with no
        window of visible markers, ``dataset.posture.window_s``).
    """
    if found is None:
        raise DataError(
            f"subject {subject}: no trial has {posture.window_s:g} s in which every marker of "
            f"{list(window_labels(mset))} is visible, for the still posture of the cluster model ({mset.source} has "
            "no files.static); shorten dataset.posture.window_s or give static trials (files.static)")
    if posture_from_trials(mset) and found.window.max_speed_mm_s > posture.max_speed_mm_s:
        raise DataError(
            f"subject {subject}: no still window for the cluster model ({mset.source} has no files.static): the "
            f"stillest {posture.window_s:g} s of its trials ({found.path.name}, frames {found.window.first_frame}-"
            f"{found.window.first_frame + found.window.n_frames - 1}) has a marker moving at "
            f"{found.window.max_speed_mm_s:.1f} mm/s, above dataset.posture.max_speed_mm_s="
            f"{posture.max_speed_mm_s:g}; raise dataset.posture.max_speed_mm_s, or give static trials (files.static)")
    return found


def check_lab_axes(subject: int, where: Path, posture_mm: dict[str, np.ndarray], mset: MarkerSet,
                   posture: PostureConfig) -> float:
    """The trunk's tilt (deg) from up in a subject's still posture, in the project's frame; it must be small.

    Parameters
    ----------
    subject : int
    where : Path
        The static trial, or the trial of the stillest window (named in the error).
    posture_mm : dict of str to array, shape (3,)
        Each trunk marker's mean position in the posture, project frame (the recording turned by
        ``mset.lab``).

    Raises
    ------
    DataError
        If the trunk's long axis (:meth:`~pipeline.core.markers.markerset.MarkerSet.trunk_long_axis`) is
        more than ``dataset.posture.max_tilt_deg`` from up: naming the subject, the lab axis the trunk
        points along (e.g. ``+y``) and ``lab.up`` of the marker-set file.
    """
    axis = mset.trunk_long_axis(posture_mm)
    tilt = tilt_deg(axis, "+z")
    if not np.isfinite(tilt):
        raise DataError(f"subject {subject}: {where}: the trunk markers of {mset.source} give no long axis "
                        f"(markers missing or on one line): {list(mset.trunk_markers)}")
    if tilt > posture.max_tilt_deg:
        suggested = nearest_axis(mset.lab.rotation.T @ axis)  # back in the lab's own axes
        if suggested == mset.lab.up:
            raise DataError(
                f"subject {subject}: the trunk in {where} leans {tilt:.0f} deg from the declared up (lab.up: "
                f"{mset.lab.up!r} of {mset.source}), more than dataset.posture.max_tilt_deg={posture.max_tilt_deg:g}: "
                "raise dataset.posture.max_tilt_deg if the subject leans that far")
        raise DataError(
            f"subject {subject}: the trunk in {where} points along the lab's {suggested} axis, {tilt:.0f} deg from "
            f"the declared up (lab.up: {mset.lab.up!r}, tolerance dataset.posture.max_tilt_deg="
            f"{posture.max_tilt_deg:g}): set lab.up: {suggested!r} in {mset.source} (and lab.forward if needed); "
            f"a wrong up axis gives wrong joint angles")
    return tilt
