"""The marker-set template (``python -m pipeline.markerset template``) from recordings in each shipped protocol.

For a recording in the protocol of each shipped marker-set file (its labels,
the other arm's and a head marker's beside them), the template's guesses,
once the keys no label can tell (file patterns, task ids, a plate's layouts)
are filled in from the shipped file, must load with the project's loader and
give the shipped file's roles.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.core.markers.markerset import MARKERSET_DIR, TOP_KEYS, MarkerSet, load_markerset
from pipeline.core.vocabulary.errors import ConfigError
from pipeline.markerset.__main__ import main
from pipeline.markerset.template import file_patterns, guess_roles, template_text
from pipeline.stages.synth.formats import read_labels, write_c3d, write_trc
from testkit.protocols import ISB_UPPER_LIMB, PLUGIN_GAIT_UPPER, write_protocol_folder

SHIPPED = ("ue_adl", "phase_space", "isb_upper_limb", "plugin_gait_upper")


def _labels(mset: MarkerSet) -> tuple[str, ...]:
    """A recording's labels in the set's protocol: the set's, the other arm's and two head markers."""
    own = mset.static_markers
    other = tuple(f"L{n[1:]}" for n in own if n.startswith("R") and f"L{n[1:]}" not in own)
    return (*own, *other, "RFHD", "LFHD")


def _recording(folder: Path, name: str) -> Path:
    """A static recording in the protocol of the shipped set ``name`` (ISB and Plug-in Gait: testkit.protocols)."""
    if name in ("isb_upper_limb", "plugin_gait_upper"):
        placements, prefix = (ISB_UPPER_LIMB, "S") if name == "isb_upper_limb" else (PLUGIN_GAIT_UPPER, "P")
        write_protocol_folder(folder, placements, prefix=prefix, tasks={"reach": 9}, n_frames=50)
        return folder / f"{prefix}01_static.c3d"
    labels = _labels(load_markerset(MARKERSET_DIR / f"{name}.yaml"))
    markers = np.random.default_rng(0).normal(0.0, 100.0, (20, len(labels), 3))
    folder.mkdir(parents=True)
    if name == "ue_adl":
        path = folder / "ADL001_static.trc"
        write_trc(path, 100.0, labels, markers)
    else:
        path = folder / "S01_T09_R1.c3d"
        write_c3d(path, 100.0, labels, markers)
    return path


def _filled(text: str, shipped: Path) -> dict:
    """The template with the keys no label tells (file patterns, task ids, a plate's layouts) from ``shipped``."""
    doc, ship = yaml.safe_load(text), yaml.safe_load(shipped.read_text())
    doc["files"], doc["tasks"] = ship["files"], ship["tasks"]
    if doc["trunk"]["kind"] == "plate":
        doc["trunk"]["layout_mm"] = ship["trunk"]["layout_mm"]
        for s, seg in doc["segments"].items():
            seg["layout_mm"] = ship["segments"][s]["layout_mm"]
        doc["model"]["nominal"] = ship["model"]["nominal"]
    return doc


@pytest.mark.parametrize("name", SHIPPED)
def test_a_filled_template_gives_the_shipped_roles(name: str, tmp_path: Path) -> None:
    shipped = MARKERSET_DIR / f"{name}.yaml"
    recording = _recording(tmp_path / "lab", name)
    out = tmp_path / "mylab.yaml"
    assert main(["template", str(recording), "-o", str(out)]) == 0
    text = out.read_text()
    # Every top key of the schema, each of the recording's labels listed, the guesses marked.
    assert set(yaml.safe_load(text)) == set(TOP_KEYS)
    assert all(n in text for n in read_labels(recording))
    assert "# GUESS" in text and "up: +z" in text
    # The task ids (and a plate's layouts) are left to fill in.
    with pytest.raises(ConfigError, match=r"mylab\.yaml: (tasks\.\w+: the paper task must be an id|trunk\.layout_mm)"):
        load_markerset(out)
    out.write_text(yaml.safe_dump(_filled(text, shipped), sort_keys=False))
    ours, theirs = load_markerset(out).to_dict(), load_markerset(shipped).to_dict()
    for key in ("trunk", "segments", "landmarks", "extra_markers", "model"):
        assert ours[key] == theirs[key], key
    assert ours.get("lab", {"up": "+z"}) == theirs.get("lab", {"up": "+z"})


def test_labels_of_no_known_protocol_leave_the_roles_to_fill(tmp_path: Path) -> None:
    labels = ("M1", "M2", "M3", "THING")
    text = template_text(labels, tmp_path / "walk01.c3d")
    doc = yaml.safe_load(text)
    assert doc["trunk"]["kind"] is None and doc["files"]["trial"] is None
    assert all(doc["segments"][s]["markers"] == [] for s in ("upper_arm", "forearm", "hand"))
    assert doc["landmarks"]["lateral_epicondyle"] is None
    assert "#   M1, M2, M3, THING" in text  # listed as not given a role
    path = tmp_path / "mylab.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="mylab.yaml: "):
        load_markerset(path)


def test_the_guesses_take_the_arm_side_with_more_labels() -> None:
    left = guess_roles(("IJ", "PX", "C7", "T8", "LAC", "LUA1", "LUA2", "LUA3", "LLE", "LME", "LRS", "LUS", "RAC"))
    assert left.side == "L" and left.trunk["acromion"] == "LAC"
    assert left.segments["upper_arm"] == ["LUA1", "LUA2", "LUA3", "LLE", "LME"]
    assert left.landmarks == {"acromion": "LAC", "lateral_epicondyle": "LLE", "medial_epicondyle": "LME",
                              "radial_styloid": "LRS", "ulnar_styloid": "LUS"}



@pytest.mark.parametrize(("name", "task"), [
    ("S01_reach_2.c3d", "reach"), ("S01_T09_R1.trc", "T09"), ("subj03_task12_rep2.csv", "task12"),
    ("ADL001FR1.csv", "FR"), ("S1-drink-3.c3d", "drink"), ("P01_static.c3d", None),
])
def test_the_file_patterns_guessed_from_a_name(name: str, task: str | None) -> None:
    trial, static, label = file_patterns(name)
    assert trial is not None and static is not None and label == task
    if task is None:
        assert re.match(static, name) and re.match(trial, "P01_reach_2.c3d")["subject"] == "01"
    else:
        m = re.match(trial, name)
        assert m is not None and m["task"] == task and int(m["subject"]) >= 1 and m["rep"] == name.split(".")[0][-1]
    assert file_patterns("walk.c3d") == (None, None, None)
