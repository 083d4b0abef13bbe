"""Marker-set files (pipeline.core.markers.markerset): the shipped sets, the schema's checks, the file-name patterns."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.core.markers.clusters import UE_ADL_RIGHT
from pipeline.core.markers.markerset import MARKERSET_DIR, MarkerSet, TrialFile, load_markerset, markerset_path
from pipeline.core.markers.models import SUPPORTS, RigidSupportMarkerModel
from pipeline.core.vocabulary.errors import ConfigError

UE_ADL = MARKERSET_DIR / "ue_adl.yaml"
PHASE_SPACE = MARKERSET_DIR / "phase_space.yaml"


def _doc(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def _write(tmp_path: Path, doc: dict, name: str = "lab.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# --- the shipped sets -----------------------------------------------------------------------------------------


def test_phase_space_file_is_the_synthetic_marker_model() -> None:
    """conf/markerset/phase_space.yaml says what pipeline/core/markers/models.py has in code, number for number."""
    model = load_markerset(PHASE_SPACE).marker_model(80.0)
    code = RigidSupportMarkerModel(hand_length_mm=80.0)
    assert model.marker_names == code.marker_names and model.reference_names == code.reference_names
    np.testing.assert_array_equal(model.nominal_params, code.nominal_params)
    np.testing.assert_array_equal(model.reference_layout_mm, code.reference_layout_mm)
    for s in SUPPORTS:
        np.testing.assert_array_equal(model.layouts_mm[s], code.layouts_mm[s])
    q = np.random.default_rng(0).uniform(-1.0, 1.0, (5, 7))
    np.testing.assert_array_equal(model.predict(q, code.nominal_params), code.predict(q, code.nominal_params))


def test_ue_adl_file_is_the_cluster_marker_set() -> None:
    mset = load_markerset(UE_ADL)
    assert mset.cluster_set() == dataclasses.replace(UE_ADL_RIGHT, name="ue_adl")
    assert mset.model.shoulder_inset_mm == 25.0 and mset.needs_static
    assert mset.model.moving_shoulder and mset.cluster_set().moving_shoulder  # the shoulder follows RSHO1-4
    assert mset.model.functional_joints  # joint centres from the clusters' motion
    assert mset.extra_markers == ("RFTP", "RFB", "RTHUM")
    assert {m.task: k for k, m in mset.tasks.items()} == {9: "F", 18: "A", 12: "D", 17: "C"}


@pytest.mark.parametrize("path", [UE_ADL, PHASE_SPACE])
def test_a_set_survives_the_manifest(path: Path) -> None:
    mset = load_markerset(path)
    again = MarkerSet.from_dict(yaml.safe_load(yaml.safe_dump(mset.to_dict())), "manifest.json")
    assert again.to_dict() == mset.to_dict()
    assert again.trial_markers == mset.trial_markers and again.static_markers == mset.static_markers


def test_moving_shoulder_is_off_unless_the_file_says_so(tmp_path: Path) -> None:
    """The option defaults to the paper's fixed shoulder, and the cluster model carries what the file says."""
    fixed = load_markerset(_write(tmp_path, _edit(_doc(UE_ADL), "model.moving_shoulder", KeyError)))
    assert not fixed.model.moving_shoulder and not fixed.cluster_set().moving_shoulder
    assert fixed.to_dict()["model"]["moving_shoulder"] is False


def test_functional_joints_are_off_unless_the_file_says_so(tmp_path: Path) -> None:
    landmarks = load_markerset(_write(tmp_path, _edit(_doc(UE_ADL), "model.functional_joints", KeyError)))
    assert not landmarks.model.functional_joints and landmarks.to_dict()["model"]["functional_joints"] is False


def test_file_names_map_to_trials() -> None:
    ue, ps = load_markerset(UE_ADL), load_markerset(PHASE_SPACE)
    assert ue.parse_name("ADL002DR3.csv") == TrialFile(2, 12, 3)
    assert ue.parse_name("ADL002CR1.c3d") == TrialFile(2, 17, 1)
    assert ue.parse_name("ADL002_static.csv") == TrialFile(2, 0, 0)
    assert ue.parse_name("ADL002DL3.csv") == "skipped"  # files.keep: side R
    assert ue.parse_name("ADL002DR3angles.csv") == "skipped"  # files.ignore
    assert ue.parse_name("ADL002XR3.csv") is None and ue.parse_name("notes.csv") is None
    assert ps.parse_name("S07_T30_R2.c3d") == TrialFile(7, 30, 2)
    assert ps.parse_name("S07_T31_R2.c3d").startswith("task label '31' is not in the task map")


def test_markerset_names_a_shipped_file_or_a_path(tmp_path: Path) -> None:
    assert markerset_path("ue_adl", tmp_path) == UE_ADL
    own = _write(tmp_path, _doc(PHASE_SPACE), "mine.yaml")
    assert markerset_path("mine.yaml", tmp_path) == own and markerset_path(str(own), Path("/")) == own
    with pytest.raises(ConfigError, match=r"dataset.markerset='vicon_plugin_gait': no marker-set file .* "
                                          r"\(shipped: .*phase_space, .*ue_adl.*; or give the path"):
        markerset_path("vicon_plugin_gait", tmp_path)


# --- the schema's checks: each names the file and the key ---------------------------------------------------------


def _edit(doc: dict, key: str, value) -> dict:
    doc = copy.deepcopy(doc)
    *parents, last = key.split(".")
    node = doc
    for p in parents:
        node = node[p]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return doc


BAD_UE_ADL = [
    ("colour", "blue", r"\(top level\): unknown key\(s\) \['colour'\]"),
    ("files.trial", r"^ADL(?P<subject>\d{3})(?P<task>[ACDF])\.csv$",
     r"files.trial: needs the named group\(s\) \(\?P<rep>"),
    ("files.trial", "^ADL(?P<subject>", r"files.trial: is not a valid regular expression"),
    ("files.static", KeyError, r"files.static: a cluster model is built from each subject's static trial"),
    ("files.keep", {"hand": "R"}, r"files.keep.hand: must name another named group of files.trial"),
    ("tasks.F", 31, r"tasks.F: the paper task must be an id 1-30"),
    ("tasks.A", 9, r"tasks: task id\(s\) \[9\] mapped from more than one recorded label"),
    ("trunk.kind", "harness", r"trunk.kind: must be one of plate, sternum_acromions, got 'harness'"),
    ("trunk.left_acromion", "LSHO1", r"trunk.left_acromion: must be a list of at least 1 marker label"),
    ("segments.hand.markers", ["RHAN1", "RHAN2"], r"segments.hand.markers: must be a list of at least 3"),
    ("segments.hand.layout_mm", [[0, 0, 0]] * 4, r"segments.hand: unknown key\(s\) \['layout_mm'\]"),
    ("segments.hand.markers", ["RHAN1", "RHAN2", "RLAR1"], r"\(labels\): label\(s\) \['RLAR1'\] named more than once"),
    ("landmarks.ulnar_styloid", KeyError, r"landmarks: missing key\(s\) \['ulnar_styloid'\]"),
    ("model.kind", "rigid_support", r"model.kind: rigid_support needs trunk.kind: plate"),
    ("model.shoulder_inset_mm", -5.0, r"model.shoulder_inset_mm: must be >= 0"),
    ("model.moving_shoulder", "yes", r"model.moving_shoulder: must be true or false, got 'yes'"),
    ("model.functional_joints", 1, r"model.functional_joints: must be true or false, got 1"),
]


@pytest.mark.parametrize(("key", "value", "message"), BAD_UE_ADL, ids=[b[0] + ":" + b[2][:20] for b in BAD_UE_ADL])
def test_a_bad_cluster_set_names_the_file_and_the_key(tmp_path: Path, key: str, value, message: str) -> None:
    path = _write(tmp_path, _edit(_doc(UE_ADL), key, value))
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        load_markerset(path)


BAD_PHASE_SPACE = [
    ("segments.forearm.layout_mm", [[0.0, 0.0, 0.0]] * 5,
     r"segments.forearm.layout_mm: must be 6 rows of 3 finite numbers"),
    ("trunk.layout_mm", KeyError, r"trunk: missing key\(s\) \['layout_mm'\]"),
    ("model.nominal.l_ua_mm", KeyError, r"model.nominal: missing key\(s\) \['l_ua_mm'\]"),
    ("model.nominal.l_ua_mm", "long", r"model.nominal.l_ua_mm: must be a finite number, got 'long'"),
    ("landmarks", {"greater_tubercle": "GT"}, r"landmarks: a rigid_support model uses no landmarks"),
    ("model.kind", "skin", r"model.kind: must be one of rigid_support, cluster, got 'skin'"),
]


@pytest.mark.parametrize(("key", "value", "message"), BAD_PHASE_SPACE, ids=[b[0] for b in BAD_PHASE_SPACE])
def test_a_bad_rigid_set_names_the_file_and_the_key(tmp_path: Path, key: str, value, message: str) -> None:
    path = _write(tmp_path, _edit(_doc(PHASE_SPACE), key, value))
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        load_markerset(path)


def test_a_task_label_that_yaml_reads_as_a_number_must_be_quoted(tmp_path: Path) -> None:
    path = tmp_path / "lab.yaml"
    path.write_text(PHASE_SPACE.read_text().replace('"12": 12', "12: 12"))
    with pytest.raises(ConfigError, match=rf"^{path}: tasks.12: the recorded task label must be text: quote it"):
        load_markerset(path)


def test_a_file_that_is_not_yaml_is_named(tmp_path: Path) -> None:
    path = tmp_path / "lab.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=rf"^{path}: not valid YAML"):
        load_markerset(path)
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match=rf"^{path}: \(top level\): must be a mapping"):
        load_markerset(path)
