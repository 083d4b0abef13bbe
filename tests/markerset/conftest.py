"""A synthetic lab folder and its marker-set file for the dry-run and command-line tests."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from pipeline.core.markers.markerset import MarkerSet, load_markerset
from testkit.cluster_lab import markerset_doc, write_cluster_lab
from testkit.recordings import rewrite_recording

#: The cluster lab's file names, with an optional arm side after the rep (``P01_reach_1L.c3d``: the left arm).
TRIAL = r"^P(?P<subject>\d+)_(?P<task>[a-z]+)_(?P<rep>\d+)(?P<side>[LR]?)\.c3d$"


def lab_markerset(root: Path, *, static: bool = True, lab: dict | None = None) -> MarkerSet:
    """The cluster lab's marker-set file (written to ``root/lab.yaml``), its files' other arm kept out and the
    database-style angle files ignored."""
    doc = markerset_doc(static=static, lab=lab)
    doc["files"] |= {"trial": TRIAL, "keep": {"side": ""}, "ignore": [r"angles\.csv$"]}
    path = root / "lab.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_markerset(path)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, MarkerSet]:
    """Two subjects, two tasks, two reps, static trials, and the files beside them."""
    root = tmp_path_factory.mktemp("lab")
    folder = write_cluster_lab(root / "files", subjects=(1, 2), reps=2, n_rest=100, n_move=100)
    (folder / "P01_reach_1angles.csv").write_text("frame,angle\n1,0.0\n")
    shutil.copy(folder / "P01_reach_1.c3d", folder / "P01_reach_1L.c3d")
    (folder / "notes").mkdir()
    (folder / "notes" / "session.txt").write_text("all fine\n")
    rewrite_recording(folder / "P02_drink_2.c3d", gap=("upper_arm_2", 0.25))
    return folder, lab_markerset(root)
