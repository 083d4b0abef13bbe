"""Every shipped protocol x file format x lab axes x static trial or none, from the synthetic arm.

Each protocol's recordings are written once, as a Z-up lab's C3D files
(:mod:`testkit.cluster_lab` for the UE-ADL-style skin clusters,
:mod:`testkit.arm_synthetic` for the Phase Space supports,
:mod:`testkit.protocols` for the ISB and Plug-in Gait sets), and then again
as TRC and in a Y-up (OpenSim) lab (:func:`testkit.recordings.rewrite_folder`:
the same float32 values, turned and reprinted, never rounded). Read with the
marker-set file that declares each lab's axes, every variant of a protocol
must import to the same dataset and so identify the same joints; read as
Z-up, the Y-up variant must stop the import. One label swap is found by
calibration's diagnoses, and the dry run lists a Y-up TRC folder.

The second part is bad input through the public entries (the synth stage,
the dry run): each error names the file, the line or key at fault, and
nothing is left written.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.core.artifacts.calibration import read_diagnoses
from pipeline.core.artifacts.raw import read_manifest
from pipeline.core.markers.markerset import MARKERSET_DIR
from pipeline.core.markers.models import CHEST_MARKER_NAMES, RigidSupportMarkerModel
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import ConfigError, DataError, PipelineError
from pipeline.markerset.__main__ import main as markerset_main
from pipeline.stages.synth.formats import write_c3d
from testkit.arm_synthetic import make_trial, subject_params
from testkit.cluster_lab import markerset_doc, write_cluster_lab
from testkit.pipeline_helpers import data_overrides, run_stage
from testkit.protocols import ISB_UPPER_LIMB, PLUGIN_GAIT_UPPER, write_protocol_folder
from testkit.recordings import rewrite_folder

FORMATS = ("c3d", "trc")
#: The lab a variant is written in (up, forward) and the ``lab:`` block its marker-set file declares.
LABS = {"z_up": (("+z", "+y"), None), "y_up": (("+y", "+x"), {"up": "+y"})}
VARIANTS = [(fmt, lab) for fmt in FORMATS for lab in LABS]
COLUMNS = ["subject", "task", "rep", "frame", *JOINT_COLUMNS]
SELECTION = ["dataset.source=recorded", "dataset.subjects=[1]", "dataset.reps=1", "rerun=off"]
#: Each protocol case: its marker-set file (shipped name or the cluster lab's), tasks, with static trials.
#: Without static trials a cluster model comes from the stillest window of the trials (each starts still:
#: the cluster lab's at rest, the ISB and Plug-in Gait ones written with ``rest_frames``); the Phase Space
#: supports need no static trial at all.
CASES = {
    "clusters": ("cluster_lab", [9, 12], True),
    "clusters_no_static": ("cluster_lab", [9, 12], False),
    "phase_space": ("phase_space", [9, 12], False),
    "isb_upper_limb": ("isb_upper_limb", [9, 12], True),
    "isb_upper_limb_no_static": ("isb_upper_limb", [9, 12], False),
    "plugin_gait_upper": ("plugin_gait_upper", [9, 12], True),
    "plugin_gait_upper_no_static": ("plugin_gait_upper", [9, 12], False),
}
ANY_SUFFIX = r"\.(c3d|trc)$"


def _markerset_doc(markerset: str, static: bool) -> dict[str, Any]:
    """The marker-set file of a protocol as data; the cluster lab's names take both suffixes."""
    if markerset != "cluster_lab":
        doc = yaml.safe_load((MARKERSET_DIR / f"{markerset}.yaml").read_text())
        if not static and markerset != "phase_space":
            del doc["files"]["static"]
        return doc
    doc = markerset_doc(static=static)
    doc["files"] = {k: v.removesuffix(r"\.c3d$") + ANY_SUFFIX for k, v in doc["files"].items()}
    return doc


def _write_markerset(root: Path, case: str, lab: dict | None) -> Path:
    markerset, _, static = CASES[case]
    doc = _markerset_doc(markerset, static)
    if lab is not None:
        doc["lab"] = dict(lab)
    path = root / f"{case}-{'z' if lab is None else lab['up'][1]}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _phase_space_source(folder: Path) -> None:
    """Two Phase Space trials of subject 1 (the synthetic supports and chest plate, occlusion gaps)."""
    rng = np.random.default_rng(5)
    model = RigidSupportMarkerModel()
    params = subject_params(rng)
    for task in (9, 12):
        trial = make_trial(rng, model, params, (1, task, 1), n_frames=150)
        path = folder / "S01" / f"S01_T{task:02d}_R1.c3d"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_c3d(path, 100.0, (*model.marker_names, *CHEST_MARKER_NAMES),
                  np.concatenate([trial.arm_lab_mm, trial.chest_lab_mm], axis=1))


def _source(root: Path, case: str) -> Path:
    """A protocol's Z-up C3D folder (tiny trials)."""
    folder = root / f"{case}-source"
    markerset, _, static = CASES[case]
    if markerset == "cluster_lab":
        write_cluster_lab(folder, static=static, n_rest=100, n_move=60)
    elif markerset == "phase_space":
        _phase_space_source(folder)
    else:
        placements, prefix = {"isb_upper_limb": (ISB_UPPER_LIMB, "S"),
                              "plugin_gait_upper": (PLUGIN_GAIT_UPPER, "P")}[markerset]
        write_protocol_folder(folder, placements, prefix=prefix, tasks={"reach": 9, "drink": 12}, n_frames=120,
                              static=static, rest_frames=0 if static else 100)
    return folder


def _overrides(root: Path, name: str, folder: Path, markerset: Path | str, tasks: list[int]) -> list[str]:
    return data_overrides(root, name=name) + SELECTION + [
        f"dataset.tasks=[{','.join(map(str, tasks))}]", f"dataset.recorded_dir={folder}",
        f"dataset.markerset={markerset}"]


@pytest.fixture(scope="module")
def matrix(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Every case's variants written and imported (the synth stage); ``out[case][(fmt, lab)]`` the run context."""
    root = tmp_path_factory.mktemp("matrix")
    out: dict[str, Any] = {"root": root}
    for case, (_, tasks, _) in CASES.items():
        source = _source(root, case)
        out[case] = {"source": source}
        for fmt, lab in VARIANTS:
            axes, block = LABS[lab]
            folder = rewrite_folder(source, root / f"{case}-{fmt}-{lab}", fmt=fmt, lab=axes)
            markerset = _write_markerset(root, case, block)
            name = f"{case}-{fmt}-{lab}"
            overrides = _overrides(root, name, folder, markerset, tasks)
            _, ctx = run_stage("synth", overrides, root / f"run-{name}-synth")
            out[case][(fmt, lab)] = {"ctx": ctx, "overrides": overrides, "folder": folder, "markerset": markerset}
    return out


def _assert_same_table(path: Path, reference: Path) -> None:
    """Same schema and the same values, bit for bit (NaN where the reference has NaN)."""
    a, b = pq.read_table(path), pq.read_table(reference)
    assert a.schema.equals(b.schema), path
    for column in a.column_names:
        x, y = a[column].to_numpy(), b[column].to_numpy()
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (path, column)


@pytest.mark.parametrize("case", list(CASES))
def test_every_variant_imports_to_the_same_dataset(matrix: dict, case: str) -> None:
    """The markers (and static postures) of C3D and TRC, Z-up and Y-up are the same, bit for bit."""
    variants = matrix[case]
    reference = variants[("c3d", "z_up")]["ctx"].raw_dir
    files = sorted(p.name for p in reference.glob("*.parquet"))
    static = CASES[case][0] != "phase_space"  # a static trial, or a still window standing in for it
    assert ("static.parquet" in files) == static, files
    for fmt, lab in VARIANTS:
        raw = variants[(fmt, lab)]["ctx"].raw_dir
        assert sorted(p.name for p in raw.glob("*.parquet")) == files, (fmt, lab)
        for name in files:
            _assert_same_table(raw / name, reference / name)
        manifest = read_manifest(raw)
        assert manifest["lab"]["up"] == LABS[lab][0][0]
        assert manifest["trials"] == [[1, t, 1] for t in CASES[case][1]]
        assert manifest["lab"]["trunk_tilt_deg"]["1"] < 25.0
        assert set(manifest["recordings"]) == set(manifest["settings"]["files"])
        for record in manifest["recordings"].values():
            assert (record["format"], record["rate_hz"], record["units"]) == (fmt, 100.0, "mm")
            assert record.get("OrigDataStartFrame") == ("1" if fmt == "trc" else None)
        if case.endswith("_no_static"):
            prefix = "S" if case.startswith("isb") else "P"
            assert manifest["still_windows"]["1"]["file"] in {f"{prefix}01_reach_1.{fmt}", f"{prefix}01_drink_1.{fmt}"}
            # The still start (100 frames, the window's length), or a few frames on: a move starts at zero speed.
            assert manifest["still_windows"]["1"]["first_frame"] < 10


def _identified(matrix: dict, case: str, variant: tuple[str, str]) -> np.ndarray:
    v = matrix[case][variant]
    ctx = None
    for stage in ("calibrate", "identify"):
        _, ctx = run_stage(stage, v["overrides"], matrix["root"] / f"run-{case}-{variant[0]}-{variant[1]}-{stage}")
    assert ctx is not None
    return pq.read_table(ctx.stage_dir("identify") / "joints").to_pandas()[COLUMNS].to_numpy()


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_every_variant_identifies_the_same_joints(matrix: dict, case: str) -> None:
    """Calibrate and identify each variant: the joints agree within 1e-9 rad across formats and lab axes."""
    reference = _identified(matrix, case, ("c3d", "z_up"))
    assert len(reference) > 0 and np.isfinite(reference[:, 4:]).mean() > 0.9
    for variant in VARIANTS[1:]:
        joints = _identified(matrix, case, variant)
        np.testing.assert_array_equal(joints[:, :4], reference[:, :4])
        assert np.nanmax(np.abs(joints[:, 4:] - reference[:, 4:])) <= 1e-9, (case, variant)
        np.testing.assert_array_equal(np.isnan(joints[:, 4:]), np.isnan(reference[:, 4:]))


def test_one_variant_pair_identifies_the_same_joints(matrix: dict) -> None:
    """The fast share of the test above: the ISB set's C3D Z-up and TRC Y-up files give the same joints."""
    a = _identified(matrix, "isb_upper_limb", ("c3d", "z_up"))
    b = _identified(matrix, "isb_upper_limb", ("trc", "y_up"))
    np.testing.assert_array_equal(a[:, :4], b[:, :4])
    assert len(a) == 240 and np.abs(a[:, 4:] - b[:, 4:]).max() <= 1e-9


def _nothing_written(root: Path, name: str) -> None:
    """No dataset (not even part of one) under ``paths.raw`` for ``dataset.name=name``."""
    left = [p for p in (root / "raw" / name).rglob("*") if p.is_file()] if (root / "raw" / name).exists() else []
    assert not [p for p in left if p.suffix in (".parquet", ".json")], left


@pytest.mark.parametrize("case", list(CASES))
def test_a_y_up_lab_read_as_z_up_fails_naming_subject_axis_and_key(matrix: dict, case: str) -> None:
    y_up = matrix[case][("trc", "y_up")]
    as_z_up = matrix[case][("trc", "z_up")]["markerset"]
    name = f"{case}-as-z-up"
    root = matrix["root"]
    overrides = _overrides(root, name, y_up["folder"], as_z_up, CASES[case][1])
    with pytest.raises(DataError, match=r"^subject 1: the trunk in .*\.trc points along the lab's \+y axis, \d+ deg "
                                        r"from the declared up \(lab.up: '\+z'.*set lab.up: '\+y' in "
                                        + re.escape(str(as_z_up))):
        run_stage("synth", overrides, root / f"run-{name}")
    _nothing_written(root, name)


def test_a_label_swap_in_a_y_up_trc_trial_is_named_by_calibration(tmp_path: Path) -> None:
    """Two upper-arm cluster labels swapped throughout one of three ISB trials, in TRC files of a Y-up lab."""
    source = tmp_path / "source"
    write_protocol_folder(source, ISB_UPPER_LIMB, prefix="S", tasks={"reach": 9, "drink": 12, "head": 17},
                          n_frames=120)
    folder = rewrite_folder(source, tmp_path / "lab", fmt="trc", lab=LABS["y_up"][0],
                            relabel={"S01_drink_1.c3d": {"RUA1": "RUA3", "RUA3": "RUA1"}})
    markerset = _write_markerset(tmp_path, "isb_upper_limb", LABS["y_up"][1])
    overrides = _overrides(tmp_path, "swap", folder, markerset, [9, 12, 17])
    run_stage("synth", overrides, tmp_path / "run-synth")
    _, ctx = run_stage("calibrate", overrides, tmp_path / "run-calibrate")
    _, swaps = read_diagnoses(ctx.stage_dir("calibrate"))
    [row] = swaps.to_pylist()
    assert (row["subject"], row["task"], row["rep"], row["cluster"]) == (1, 12, 1, "upper_arm")
    assert row["permutation"] == "RUA1<->RUA3"
    assert row["n_frames"] == row["n_frames_total"] == 120 and row["after_mm"] < 2.0 < 10.0 < row["before_mm"]


def test_the_dry_run_lists_a_y_up_trc_folder(matrix: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    v = matrix["isb_upper_limb"][("trc", "y_up")]
    out = tmp_path / "check.json"
    assert markerset_main(["check", str(v["folder"]), "--markerset", str(v["markerset"]), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["error"] is None and doc["ignored"] == []
    matched = {m["file"]: m for m in doc["matched"]}
    assert {f: m["kind"] for f, m in matched.items()} == {
        "S01_static.trc": "static", "S01_reach_1.trc": "trial", "S01_drink_1.trc": "trial"}
    assert (matched["S01_drink_1.trc"]["task"], matched["S01_drink_1.trc"]["rep"]) == (12, 1)
    for entry in matched.values():
        assert all(r["missing"] == [] for r in entry["roles"]), entry["file"]
        assert set(entry["visible"].values()) == {1.0}, entry["file"]
    roles = {r["role"]: r["found"] for r in matched["S01_static.trc"]["roles"]}
    assert roles["trunk.ij"] == ["IJ"] and roles["landmarks.acromion"] == ["RAC"]
    subject = doc["lab_axes"]["subjects"]["1"]
    assert subject["ok"] and subject["trunk_axis"] == "+y" and subject["posture"] == "static trial"
    assert subject["file"] == "S01_static.trc" and subject["tilt_deg"] < 25.0
    trials = doc["selection"]["files"]["trials"]
    assert [(t["subject"], t["task"], t["rep"], t["file"]) for t in trials] == [
        (1, 9, 1, "S01_reach_1.trc"), (1, 12, 1, "S01_drink_1.trc")]
    assert doc["selection"]["files"]["statics"] == {"1": "S01_static.trc"}
    assert "S01_static.trc" in text and "+y" in text


# --- bad input, through the synth stage ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def isb_trc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny ISB lab as Z-up TRC files (a static trial, two trials), copied by each bad-input test."""
    root = tmp_path_factory.mktemp("isb-trc")
    source = root / "source"
    write_protocol_folder(source, ISB_UPPER_LIMB, prefix="S", tasks={"reach": 9, "drink": 12}, n_frames=40)
    return rewrite_folder(source, root / "trc", fmt="trc")


def _bad_import(tmp_path: Path, isb_trc: Path, *, edit_file=None, edit_doc=None) -> tuple[PipelineError, Path, Path]:
    """Copy the ISB TRC lab, apply ``edit_file(folder)`` and ``edit_doc(doc)``, run synth: its error, folder, file."""
    import shutil

    folder = tmp_path / "lab"
    shutil.copytree(isb_trc, folder)
    if edit_file is not None:
        edit_file(folder)
    doc = _markerset_doc("isb_upper_limb", True)
    if edit_doc is not None:
        edit_doc(doc)
    markerset = tmp_path / "isb.yaml"
    markerset.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(PipelineError) as raised:
        run_stage("synth", _overrides(tmp_path, "bad", folder, markerset, [9, 12]), tmp_path / "run")
    _nothing_written(tmp_path, "bad")
    return raised.value, folder, markerset


def _edit_line(path: Path, number: int, edit) -> None:
    lines = path.read_text().split("\n")
    lines[number - 1] = edit(lines[number - 1])
    path.write_text("\n".join(lines))


def test_a_trc_row_with_an_extra_column(tmp_path: Path, isb_trc: Path) -> None:
    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=lambda f: _edit_line(
        f / "S01_drink_1.trc", 12, lambda line: line + "\t1.5"))
    assert isinstance(error, DataError)
    cells = 2 + 3 * len(ISB_UPPER_LIMB)
    assert str(error) == f"{folder / 'S01_drink_1.trc'}: line 12 has {cells + 1} cells, expected {cells} (Frame#, " \
                         "Time and 3 per marker of line 4)"


def test_a_trc_cell_that_is_not_a_number(tmp_path: Path, isb_trc: Path) -> None:
    """A row's cell in the wrong place (text where a coordinate belongs) is named by line and column.

    A row with fewer cells is not an error: writers drop a row's trailing empty cells, so its last
    markers are read as missing (the module docstring of the readers)."""
    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=lambda f: _edit_line(
        f / "S01_reach_1.trc", 9, lambda line: "\t".join([*line.split("\t")[:2], "abc", *line.split("\t")[3:]])))
    assert isinstance(error, DataError)
    assert str(error) == f"{folder / 'S01_reach_1.trc'}: line 9, column 3 (IJ X): 'abc' is not a number"


def test_a_trc_whose_marker_line_disagrees_with_num_markers(tmp_path: Path, isb_trc: Path) -> None:
    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=lambda f: _edit_line(
        f / "S01_static.trc", 4, lambda line: line.replace("\tT8\t\t", "\t")))
    assert isinstance(error, DataError)
    assert str(error) == f"{folder / 'S01_static.trc'}: line 4 names 14 marker(s), but line 3 says NumMarkers 15"


def test_a_trc_without_data_rate(tmp_path: Path, isb_trc: Path) -> None:
    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=lambda f: _edit_line(
        f / "S01_static.trc", 2, lambda line: line.replace("DataRate", "FrameRate")))
    assert isinstance(error, DataError)
    assert str(error).startswith(f"{folder / 'S01_static.trc'}: line 2 has no DataRate keyword")


@pytest.mark.parametrize("units", ["cm", "in"])
def test_a_trc_in_other_units(tmp_path: Path, isb_trc: Path, units: str) -> None:
    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=lambda f: _edit_line(
        f / "S01_reach_1.trc", 3, lambda line: line.replace("\tmm\t", f"\t{units}\t")))
    assert isinstance(error, DataError)
    assert str(error) == f"{folder / 'S01_reach_1.trc'}: line 3: Units {units!r} is not one of ['m', 'mm']"


def test_a_declared_axis_the_data_contradict(tmp_path: Path, isb_trc: Path) -> None:
    """Z-up files declared Y-up: the trunk then points along the lab's +z, named with the key to set."""
    error, folder, markerset = _bad_import(tmp_path, isb_trc, edit_doc=lambda d: d.update(lab={"up": "+y"}))
    assert isinstance(error, DataError)
    assert str(error).startswith(f"subject 1: the trunk in {folder / 'S01_static.trc'} points along the lab's +z "
                                 "axis, 90 deg from the declared up (lab.up: '+y', tolerance "
                                 f"dataset.posture.max_tilt_deg=45): set lab.up: '+z' in {markerset}")


@pytest.mark.parametrize(("role", "edit"), [
    ("landmarks.lateral_epicondyle", lambda d: d["landmarks"].update(lateral_epicondyle=None)),
    ("segments.forearm.markers", lambda d: d["segments"]["forearm"].update(markers=[])),
    ("trunk.px", lambda d: d["trunk"].update(px="")),
])
def test_a_role_left_empty_in_the_markerset_file(tmp_path: Path, isb_trc: Path, role: str, edit) -> None:
    error, _, markerset = _bad_import(tmp_path, isb_trc, edit_doc=edit)
    assert isinstance(error, ConfigError), type(error).__mro__
    lines, line = markerset.read_text().split("\n"), 0
    for part in role.split("."):  # each key of the path, the first one below the one before
        line = next(i for i in range(line + 1, len(lines) + 1) if lines[i - 1].strip().startswith(f"{part}:"))
    assert str(error).startswith(f"{markerset}: {role}: must be "), str(error)
    assert str(error).endswith(f" (line {line})"), str(error)


def test_a_label_that_no_recording_has(tmp_path: Path, isb_trc: Path) -> None:
    def misspell(doc: dict) -> None:
        doc["landmarks"]["lateral_epicondyle"] = "RLE_"
        doc["segments"]["upper_arm"]["markers"] = [m if m != "RLE" else "RLE_" for m in
                                                   doc["segments"]["upper_arm"]["markers"]]

    error, folder, markerset = _bad_import(tmp_path, isb_trc, edit_doc=misspell)
    assert isinstance(error, ConfigError), type(error).__mro__
    assert str(error).startswith(f"{markerset} names label(s) that no selected recording has: RLE_ "
                                 "(segments.upper_arm.markers, landmarks.lateral_epicondyle)"), str(error)
    assert str(folder) in str(error)


def test_two_files_for_one_trial(tmp_path: Path, isb_trc: Path) -> None:
    def twin(folder: Path) -> None:
        rewrite_folder(isb_trc.parent / "source", folder, fmt="c3d")

    error, folder, _ = _bad_import(tmp_path, isb_trc, edit_file=twin)
    assert isinstance(error, DataError)
    assert str(error) == f"both {folder / 'S01_drink_1.c3d'} and {folder / 'S01_drink_1.trc'} are trial (1, 12, 1): " \
                         "keep one"
