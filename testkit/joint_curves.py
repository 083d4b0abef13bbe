"""Synthetic joint trajectories for the normalize/fpca tests and benchmark.

Point-to-point arm motions made of minimum-jerk segments between postures,
with rest at both ends (like a recorded ADL trial), so a trial is
:math:`q(s) = f((s + T) / S)` of a known task profile ``f``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.core.artifacts.raw import TRUTH_JOINTS

RATE_HZ = 100.0


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1 on tau in [0, 1], held outside."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


class TaskProfile:
    """A task's joint profile ``f(t)``, t in [0, duration_s] (held outside).

    Rest for the first and last ``rest`` fraction, then ``n_moves`` minimum-
    jerk moves through random postures and back towards the start region.
    """

    def __init__(self, rng: np.random.Generator, duration_s: float = 3.0, n_moves: int = 2, rest: float = 0.15):
        self.duration_s = duration_s
        self.start = rng.uniform(-0.3, 0.3, 7)
        self.postures = [self.start]
        for _ in range(n_moves):
            self.postures.append(self.postures[-1] + rng.uniform(-0.8, 0.8, 7))
        edges = np.linspace(rest, 1 - rest, n_moves + 1)
        self.edges = edges

    def __call__(
        self, t: np.ndarray, amplitude: np.ndarray | None = None, offset: np.ndarray | None = None
    ) -> np.ndarray:
        """Joint angles (rad), shape (len(t), 7)."""
        u = np.asarray(t, dtype=float) / self.duration_s
        q = np.broadcast_to(self.postures[0], (u.size, 7)).copy()
        for k in range(len(self.postures) - 1):
            tau = (u - self.edges[k]) / (self.edges[k + 1] - self.edges[k])
            step = self.postures[k + 1] - self.postures[k]
            if amplitude is not None:
                step = step * amplitude[k]
            q += min_jerk(tau)[:, None] * step[None, :]
        if offset is not None:
            q += offset
        return q


def warped_trial(
    profile: TaskProfile, stretch: float, shift_s: float, pad_end_s: float = 0.3, **kw
) -> tuple[np.ndarray, np.ndarray]:
    """A trial with ``q(S t - T) = f(t)``: returns (time_s, q (n, 7)).

    The trial's span covers the warped window ``[-T, S d - T]`` (``T <= 0``
    means the trial starts with extra rest) plus ``pad_end_s``.
    """
    end = stretch * profile.duration_s - shift_s + pad_end_s
    time_s = np.arange(0.0, end, 1.0 / RATE_HZ)
    return time_s, profile((time_s + shift_s) / stretch, **kw)


def make_dataset(
    seed: int = 0,
    subjects: int = 3,
    tasks: tuple[int, ...] = (1, 12, 22),
    reps: int = 2,
    nan_trials: tuple[tuple[int, int, int], ...] = (),
    noise_rad: float = 0.002,
) -> pa.Table:
    """Joint table (schema TRUTH_JOINTS) of warped, subject-varied trials, white noise of ``noise_rad`` std added."""
    rng = np.random.default_rng(seed)
    profiles = {t: TaskProfile(np.random.default_rng(1000 + t), duration_s=rng.uniform(2.5, 4.0)) for t in tasks}
    cols: dict[str, list] = {k: [] for k in TRUTH_JOINTS.names}
    for s in range(1, subjects + 1):
        subj_offset = rng.normal(0, 0.1, 7)
        for t in tasks:
            for r in range(1, reps + 1):
                stretch = rng.uniform(0.8, 1.25)
                shift = -rng.uniform(0.0, 0.4)
                amp = rng.normal(1.0, 0.15, (len(profiles[t].postures) - 1, 1))
                time_s, q = warped_trial(profiles[t], stretch, shift, amplitude=amp,
                                         offset=subj_offset + rng.normal(0, 0.03, 7))
                q = q + rng.normal(0, noise_rad, q.shape)
                if (s, t, r) in nan_trials:
                    q[q.shape[0] // 2 : q.shape[0] // 2 + 30] = np.nan
                n = time_s.size
                cols["subject"].append(np.full(n, s, np.int16))
                cols["task"].append(np.full(n, t, np.int8))
                cols["rep"].append(np.full(n, r, np.int8))
                cols["frame"].append(np.arange(n, dtype=np.int32))
                cols["time_s"].append(time_s)
                for j in range(7):
                    cols[f"q{j + 1}"].append(q[:, j])
    return pa.table({k: np.concatenate(v) for k, v in cols.items()}, schema=TRUTH_JOINTS)


def write_joints_folder(table: pa.Table, ctx) -> Path:
    """Make ``table`` the identify stage's output for ``ctx``'s settings (``joints/``, one file per subject)."""
    from pipeline.core.artifacts.joints import joints_folder, write_joints_table
    from testkit.pipeline_helpers import write_stage_output

    return joints_folder(write_stage_output(ctx, "identify", lambda folder: write_joints_table(folder, table)))


def compose_config(overrides: list[str]):
    """The pipeline's config composed as the command line would (no Hydra run)."""
    from hydra import compose, initialize_config_dir

    from pipeline.config import register_configs

    register_configs()
    conf_dir = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def stage_context(tmp_path: Path, name: str = "t", extra: list[str] | None = None):
    """(cfg, ctx) for a dataset ``name`` under ``tmp_path`` (raw/, processed/, run/).

    ``cfg`` is typed, as the stages get it.
    """
    from pipeline.config import resolve_config
    from testkit.pipeline_helpers import context_for

    overrides = [
        "+stage=normalize",
        f"dataset.name={name}",
        f"paths.raw={tmp_path / 'raw'}",
        f"paths.processed={tmp_path / 'processed'}",
        *(extra or []),
    ]
    cfg = resolve_config(compose_config(overrides))
    return cfg, context_for(cfg, tmp_path / "run")
