"""Shared fixtures.

``tiny_dataset`` generates a small synthetic dataset once per test session
(2 subjects x tasks 1, 6, 12 x 2 repetitions) with the real synth stage;
tests that need other data make their own with ``testkit.pipeline_helpers``.
``basis`` is the planner's stand-in fPCA basis (:func:`testkit.demo_basis.demo_basis`;
the real one needs the whole chain), for the trajectory, plan and sweep tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pipeline.core.artifacts.fpca import write_basis
from pipeline.core.motion.trajectory import BasisInterpolant
from testkit.demo_basis import demo_basis
from testkit.pipeline_helpers import data_overrides, run_stage


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@dataclass(frozen=True)
class TinyDataset:
    """A generated test dataset: overrides that select it, and its folders."""

    overrides: list[str]
    raw_dir: Path
    processed_dir: Path
    run_dir: Path


TINY_SELECTION = ["dataset.subjects=2", "dataset.tasks=[1,6,12]", "dataset.reps=2"]


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> TinyDataset:
    """A small synthetic dataset in a session temp folder (read-only for tests)."""
    root = tmp_path_factory.mktemp("tiny")
    overrides = data_overrides(root) + TINY_SELECTION
    _, ctx = run_stage("synth", overrides, root / "run-synth")
    return TinyDataset(overrides=overrides, raw_dir=ctx.raw_dir, processed_dir=ctx.processed_dir, run_dir=ctx.run_dir)


@pytest.fixture(scope="session")
def basis():
    return demo_basis()


@pytest.fixture(scope="session")
def interp(basis) -> BasisInterpolant:
    return BasisInterpolant.from_basis(basis, warp="auto")


@pytest.fixture(scope="session")
def basis_dir(tmp_path_factory, basis) -> Path:
    folder = tmp_path_factory.mktemp("basis")
    write_basis(basis, folder)
    return folder
