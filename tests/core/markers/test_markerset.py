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


def test_the_lab_block_declares_the_axes_and_defaults_to_z_up(tmp_path: Path) -> None:
    """``lab`` is optional (z up, the project's frame); a declared one survives the manifest, the default is
    left out of it (so a set that declares none keeps its dataset key)."""
    default = load_markerset(UE_ADL)
    assert default.lab.up == "+z" and default.lab.forward is None and not default.lab.declared
    np.testing.assert_array_equal(default.lab.rotation, np.eye(3))
    assert "lab" not in default.to_dict()
    explicit = load_markerset(_write(tmp_path, _doc(UE_ADL) | {"lab": {"up": "+z"}}))
    assert explicit.to_dict() == default.to_dict()
    y_up = load_markerset(_write(tmp_path, _doc(UE_ADL) | {"lab": {"up": "+y", "forward": "-z"}}, "y.yaml"))
    assert y_up.to_dict()["lab"] == {"up": "+y", "forward": "-z"}
    again = MarkerSet.from_dict(yaml.safe_load(yaml.safe_dump(y_up.to_dict())), "manifest.json")
    assert again.lab == y_up.lab
    # The lab's +y (up) becomes the project's z, its -z (forward) the project's y: a proper rotation.
    np.testing.assert_array_equal(y_up.lab.rotation @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(y_up.lab.rotation @ [0.0, 0.0, -1.0], [0.0, 1.0, 0.0])
    assert np.linalg.det(y_up.lab.rotation) == pytest.approx(1.0)


def test_a_cluster_set_may_have_no_static_trials(tmp_path: Path) -> None:
    """Without files.static the cluster model's posture comes from the trials (the importer's still window)."""
    mset = load_markerset(_write(tmp_path, _edit(_doc(UE_ADL), "files.static", KeyError)))
    assert mset.files.static is None and mset.needs_static
    assert mset.parse_name("ADL002_static.csv") is None  # no longer a static trial: matched by no pattern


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
    ("lab", "+y", r"lab: must be a mapping, got str '\+y'"),
    ("lab", {"up": "y"}, r"lab.up: must be one of \+x, -x, \+y, -y, \+z, -z \(a sign and a lab axis\), got 'y'"),
    ("lab", {"up": "+Y"}, r"lab.up: must be one of .*, got '\+Y'"),
    ("lab", {"up": "+y", "forward": 1}, r"lab.forward: must be one of .*, got 1"),
    ("lab", {"up": "+y", "forward": "+y"}, r"lab.forward: '\+y' is lab.up itself \('\+y'\): forward must be "
                                           r"perpendicular to up, one of \+x, -x, \+z, -z"),
    ("lab", {"up": "-x", "forward": "+x"}, r"lab.forward: '\+x' is the opposite of lab.up \('-x'\)"),
    ("lab", {"down": "-z"}, r"lab: unknown key\(s\) \['down'\] \(allowed: up, forward\)"),
    ("files.keep", {"hand": "R"}, r"files.keep.hand: must name another named group of files.trial"),
    ("tasks.F", 31, r"tasks.F: the paper task must be an id 1-30"),
    ("tasks.A", 9, r"tasks: task id\(s\) \[9\] mapped from more than one recorded label"),
    ("trunk.kind", "harness", r"trunk.kind: must be one of plate, sternum_acromions, isb_thorax, got 'harness'"),
    ("trunk.left_acromion", "LSHO1", r"trunk.left_acromion: must be a list of at least 1 marker label"),
    ("segments.hand.markers", [], r"segments.hand.markers: must be a list of at least 1"),
    ("segments.hand.layout_mm", [[0, 0, 0]] * 4, r"segments.hand: unknown key\(s\) \['layout_mm'\]"),
    ("segments.hand.markers", ["RHAN1", "RHAN2", "RLAR1"],
     r"segments.hand.markers: label 'RLAR1' is also segments.forearm.markers: a marker sits on one body"),
    ("segments.hand.markers", ["RHAN1", "RHAN2", "RHAN1"],
     r"segments.hand.markers: label\(s\) \['RHAN1'\] named more than once in one list"),
    ("segments.hand.markers", ["RHAN1", "RHAN2", "STRN"], r"segments.hand.markers: label 'STRN' is also trunk.sternum"),
    ("trunk.left_acromion", ["RSHO1", "RSHO2", "RSHO3", "RSHO4"],
     r"trunk.right_acromion: label 'RSHO1' is also trunk.left_acromion"),
    ("landmarks.medial_epicondyle", "RLEP", r"landmarks.medial_epicondyle: label 'RLEP' is also "
                                            r"landmarks.lateral_epicondyle: two landmarks are two places"),
    ("landmarks.greater_tubercle", KeyError, r"landmarks: give the shoulder's landmark: greater_tubercle or"),
    ("landmarks.acromion", "RSHO1", r"landmarks: give the shoulder's landmark: .*one of the two"),
    ("trunk.right_acromion", ["RSHO1", "RSHO2"],
     r"model.moving_shoulder: trunk.right_acromion has 2 markers \['RSHO1', 'RSHO2'\]: the shoulder follows one"),
    ("segments.hand.markers", ["RHAN1", "RHAN2"], r"model.functional_joints: needs at least 3 markers on each segment"),
    ("model.acromion_inset_mm", -1.0, r"model.acromion_inset_mm: must be >= 0"),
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


# --- ISB and Plug-in Gait sets: one label in several roles, the ISB thorax, the single acromion ----------------

ISB = MARKERSET_DIR / "isb_upper_limb.yaml"
PLUGIN_GAIT = MARKERSET_DIR / "plugin_gait_upper.yaml"


@pytest.mark.parametrize("path", [ISB, PLUGIN_GAIT])
def test_an_isb_thorax_set_survives_the_manifest(path: Path) -> None:
    mset = load_markerset(path)
    again = MarkerSet.from_dict(yaml.safe_load(yaml.safe_dump(mset.to_dict())), "manifest.json")
    assert again.to_dict() == mset.to_dict() and again.static_markers == mset.static_markers


def test_the_isb_set_gives_labels_two_roles() -> None:
    mset = load_markerset(ISB)
    assert mset.trunk.thorax == ("IJ", "PX", "C7", "T8") and mset.trunk.acromion == ("RAC",)
    assert mset.trunk_markers == ("IJ", "PX", "C7", "T8", "RAC")  # what the raw dataset keeps of the trunk
    cset = mset.cluster_set()
    assert cset.trunk_markers == ("IJ", "PX", "C7", "T8")  # the frame is fitted to the thorax alone
    assert cset.right_shoulder == ("RAC",) and cset.moving_shoulder and cset.acromion == "RAC"
    assert cset.greater_tubercle is None and cset.landmarks == ("RAC", "RLE", "RME", "RRS", "RUS")
    # The static trial holds each label once, though RAC, RLE, RME, RRS and RUS are landmarks too.
    assert len(set(mset.static_markers)) == len(mset.static_markers) == len(mset.trial_markers)
    assert mset.key_of("RRS") == "segments.forearm.markers" and mset.key_of("C7") == "trunk.c7"
    assert mset.key_of("RAC") == "trunk.acromion"


def test_plugin_gait_has_no_medial_epicondyle() -> None:
    mset = load_markerset(PLUGIN_GAIT)
    assert "medial_epicondyle" not in mset.landmarks and mset.model.elbow_inset_mm == 35.0
    assert mset.cluster_set().medial_epicondyle is None and mset.segments["hand"].markers == ("RFIN",)
    assert mset.to_dict()["model"]["elbow_inset_mm"] == 35.0


def test_a_fixed_shoulder_needs_no_acromion(tmp_path: Path) -> None:
    doc = _edit(_edit(_doc(ISB), "trunk.acromion", KeyError), "model.moving_shoulder", False)
    mset = load_markerset(_write(tmp_path, doc))
    assert mset.trunk.acromion == () and not mset.cluster_set().moving_shoulder
    assert mset.trunk_markers == ("IJ", "PX", "C7", "T8") and "RAC" in mset.static_markers  # still the landmark


BAD_ISB = [
    ("trunk.c7", "IJ", r"trunk.c7: label 'IJ' is also trunk.ij: a marker sits on one body"),
    ("trunk.t8", KeyError, r"trunk: missing key\(s\) \['t8'\]"),
    ("trunk.acromion", "PX", r"trunk.acromion: label 'PX' is also trunk.px"),
    ("trunk.acromion", KeyError, r"model.moving_shoulder: true needs trunk.acromion: the arm-side acromion marker"),
    ("trunk.acromion", ["RAC", "RAC2"], r"model.moving_shoulder: trunk.acromion has 2 markers"),
    ("segments.forearm.markers", ["RRS", "RUS", "RLE"],
     r"segments.forearm.markers: label 'RLE' is also segments.upper_arm.markers"),
    ("segments.upper_arm.markers", ["RUA1", "RUA2", "RUA1"],
     r"segments.upper_arm.markers: label\(s\) \['RUA1'\] named more than once in one list"),
    ("landmarks.radial_styloid", "RUS", r"landmarks.ulnar_styloid: label 'RUS' is also landmarks.radial_styloid"),
    ("model.functional_joints", True,
     r"model.functional_joints: needs at least 3 markers on each segment .*segments.forearm.markers has 2"),
    ("trunk.kind", "sternum_acromions", r"trunk: unknown key\(s\) \['ij', 'px', 'c7', 't8', 'acromion'\]"),
]


@pytest.mark.parametrize(("key", "value", "message"), BAD_ISB, ids=[b[0] + ":" + b[2][:24] for b in BAD_ISB])
def test_a_bad_isb_set_names_the_file_and_the_key(tmp_path: Path, key: str, value, message: str) -> None:
    path = _write(tmp_path, _edit(_doc(ISB), key, value))
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        load_markerset(path)
