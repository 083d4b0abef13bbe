"""The checked trials kept on disk between the normalize stage's passes.

They are written and read back subject by subject, never all in memory.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.normalize.joint_trials import JointTrial


class CleanedTrials:
    """The trials that passed :func:`~pipeline.stages.normalize.joint_trials.clean_trial`, one file per subject.

    The stage checks every trial once (the first pass, which also gives the
    durations the references are chosen from) and reads the checked trials
    back from here for each later pass, instead of reading and checking the
    joint tables again or holding them all. Files are plain ``.npy`` arrays
    (the exact float64 samples, so a trial read back has the same bits).

    Parameters
    ----------
    folder : Path
        A folder of its own inside the stage's temporary output (removed when
        the ``with`` block ends; a killed run's goes with its temporary output).
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=False)
        self._subjects: list[set[int]] = []  # the subjects in each part

    def _path(self, part: int, what: str) -> Path:
        return self.folder / f"part-{part}-{what}.npy"

    def add(self, trials: list[JointTrial]) -> None:
        """Keep the checked trials of one part of the input (one subject's partition), in key order."""
        part = len(self._subjects)
        keys = np.array([tr.key for tr in trials], dtype=np.int64).reshape(len(trials), 3)
        n_frames = np.array([tr.q_rad.shape[0] for tr in trials], dtype=np.int64)
        dt = np.array([tr.dt_s for tr in trials], dtype=np.float64)
        q = np.concatenate([tr.q_rad for tr in trials]) if trials else np.empty((0, 7))
        for what, array in (("keys", keys), ("n_frames", n_frames), ("dt", dt), ("q", q)):
            np.save(self._path(part, what), array, allow_pickle=False)
        self._subjects.append({tr.key.subject for tr in trials})

    def part(self, part: int) -> list[JointTrial]:
        """The trials of one part, as they were added."""
        keys, n_frames, dt, q = (np.load(self._path(part, what), allow_pickle=False)
                                 for what in ("keys", "n_frames", "dt", "q"))
        stops = np.cumsum(n_frames)
        return [
            JointTrial(key=TrialKey(*(int(v) for v in k)), q_rad=q[stop - n:stop], dt_s=float(d))
            for k, n, stop, d in zip(keys, n_frames, stops, dt, strict=True)
        ]

    def __iter__(self) -> Iterator[list[JointTrial]]:
        """Every part's trials, in the order they were added."""
        for part in range(len(self._subjects)):
            yield self.part(part)

    def batches(self, min_trials: int) -> Iterator[list[JointTrial]]:
        """The trials in batches of whole parts (subjects), each of at least ``min_trials`` (but the last)."""
        batch: list[JointTrial] = []
        for trials in self:
            batch.extend(trials)
            if len(batch) >= min_trials:
                yield batch
                batch = []
        if batch:
            yield batch

    def trials(self, keys: set[TrialKey]) -> dict[TrialKey, JointTrial]:
        """The trials ``keys``, reading only the parts that hold their subjects."""
        wanted = {k.subject for k in keys}
        parts = [i for i, subjects in enumerate(self._subjects) if subjects & wanted]
        return {tr.key: tr for i in parts for tr in self.part(i) if tr.key in keys}

    def remove(self) -> None:
        """Delete the files."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> CleanedTrials:
        return self

    def __exit__(self, *exc: object) -> None:
        self.remove()
