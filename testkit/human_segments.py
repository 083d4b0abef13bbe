"""Smooth human-like joint segments for the evaluate protocol's tests (test builder)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from pipeline.core.vocabulary.trials import TrialKey
from pipeline.stages.evaluate.protocol import HumanSegment
from pipeline.stages.evaluate.segments import Segment
from testkit.joint_curves import min_jerk


def human_segments(subjects: Iterable[int], tasks: Iterable[int] = (1,), reps: int = 3,
                   seed: int = 0) -> list[HumanSegment]:
    """One 1 s segment per subject, task and rep (1..reps), sampled at 100 Hz.

    Each is a random start pose (rad, spread 0.2) plus a minimum-jerk rise of random size per joint
    (about 0.5 rad), so fits and baselines see motions of the right shape; ``seed`` fixes them all.
    """
    rng = np.random.default_rng(seed)
    out = []
    for s in subjects:
        for t in tasks:
            for r in range(1, reps + 1):
                time_s = np.arange(0, 1.0, 0.01)
                u = time_s / time_s[-1]
                q = rng.normal(0, 0.2, 7) + np.outer(min_jerk(u), rng.normal(0.5, 0.1, 7))
                out.append(HumanSegment(TrialKey(s, t, r), Segment(0, time_s.size - 1, 0.0, time_s[-1], "hold"), 0,
                                        time_s.size - 1, time_s, q))
    return out
