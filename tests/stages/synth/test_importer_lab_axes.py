"""A lab's declared axes and its still postures at import (pipeline.stages.synth.importer, writer).

The same synthetic cluster lab (testkit/cluster_lab.py) is written in a Z-up
lab, a Y-up lab and a lab whose -x is up; imported with the matching
``lab:`` block, calibrated and identified, each gives the Z-up lab's joint
angles. Read as Z-up, the Y-up files stop the import. Without static trials,
the cluster model comes from the stillest window of each subject's trials.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.core.artifacts.raw import read_manifest
from pipeline.core.markers.lab_axes import lab_rotation, sternum_acromions_long_axis, tilt_deg
from pipeline.core.markers.markerset import MARKERSET_DIR
from pipeline.core.markers.models import CHEST_MARKER_NAMES, RigidSupportMarkerModel
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.stages.synth.formats import write_c3d
from testkit.arm_synthetic import make_trial, subject_params
from testkit.cluster_lab import LEFT_ACROMION_MM, RIGHT_ACROMION_MM, STERNUM_MM, markerset_doc, write_cluster_lab
from testkit.pipeline_helpers import check_start_up, data_overrides, run_stage
from testkit.recordings import rewrite_folder

COLUMNS = ["subject", "task", "rep", "frame", *JOINT_COLUMNS]
SELECTION = ["dataset.source=recorded", "dataset.subjects=[1]", "dataset.tasks=[9,12]", "dataset.reps=1",
             "rerun=off"]
#: Each case: the lab the files are written in (up, forward), the marker set's lab block, static trials.
CASES = {
    "z_up": (("+z", "+y"), None, True),
    # OpenSim's axes as written; the file names only up (forward +x: the heading differs, no angle does).
    "y_up": (("+y", "-z"), {"up": "+y"}, True),
    "minus_x_up": (("-x", "-y"), {"up": "-x", "forward": "-y"}, True),
    "no_static": (("+z", "+y"), None, False),
}


def _overrides(root: Path, case: str, folder: Path, markerset: Path, *extra: str) -> list[str]:
    return data_overrides(root, name=case) + SELECTION + [f"dataset.recorded_dir={folder}",
                                                          f"dataset.markerset={markerset}", *extra]


def _lab(root: Path, case: str, markerset_lab: dict | None = None, truth: dict | None = None) -> tuple[Path, Path]:
    (up, forward), lab, static = CASES[case]
    z_up = write_cluster_lab(root / f"{case}-z-up", static=static, truth=truth)
    folder = rewrite_folder(z_up, root / f"{case}-files", lab=(up, forward))
    markerset = root / f"{case}.yaml"
    markerset.write_text(yaml.safe_dump(markerset_doc(static=static, lab=markerset_lab or lab)))
    return folder, markerset


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every case through synth, calibrate and identify."""
    root = tmp_path_factory.mktemp("lab-axes")
    out: dict = {"truth": {}}
    for case in CASES:
        folder, markerset = _lab(root, case, truth=out["truth"])
        for stage in ("synth", "calibrate", "identify"):
            _, out[case] = run_stage(stage, _overrides(root, case, folder, markerset), root / f"run-{case}-{stage}")
    return out


def _joints(ctx) -> np.ndarray:
    return pq.read_table(ctx.stage_dir("identify") / "joints").to_pandas()[COLUMNS].to_numpy()


def test_a_declared_lab_gives_the_z_up_labs_joints(imported: dict) -> None:
    reference = _joints(imported["z_up"])
    assert len(reference) == 800
    for case in ("y_up", "minus_x_up"):
        joints = _joints(imported[case])
        np.testing.assert_array_equal(joints[:, :4], reference[:, :4])
        assert np.abs(joints[:, 4:] - reference[:, 4:]).max() <= 1e-9, case
    manifest = read_manifest(imported["y_up"].raw_dir)
    assert manifest["lab"]["up"] == "+y" and manifest["lab"]["forward"] == "+x"
    assert manifest["marker_set"]["lab"] == {"up": "+y"}
    # The trunk's axis leans as the synthetic trunk's markers make it (the sternum 40 mm below and in front).
    upright = sternum_acromions_long_axis(STERNUM_MM, LEFT_ACROMION_MM, RIGHT_ACROMION_MM)
    assert manifest["lab"]["trunk_tilt_deg"]["1"] == pytest.approx(tilt_deg(upright, "+z"), abs=0.5)
    # A lab that declares its axes exactly as they were written holds the Z-up lab's markers, bit for bit.
    for name in ("markers.parquet", "static.parquet"):
        a = pq.read_table(imported["z_up"].raw_dir / name)
        b = pq.read_table(imported["minus_x_up"].raw_dir / name)
        assert a.equals(b), name


def test_the_joints_are_the_arms(imported: dict) -> None:
    """The identified joints follow the synthetic arm's (the cluster model fits it: a test of the test lab)."""
    joints = _joints(imported["z_up"])
    for task in (9, 12):
        q = joints[joints[:, 1] == task, 4:]
        assert np.abs(q - imported["truth"][(1, task, 1)]).max() < 0.05, task


def test_a_y_up_lab_read_as_z_up_stops_the_import(tmp_path: Path) -> None:
    folder, markerset = _lab(tmp_path, "y_up", markerset_lab={"up": "+z"})
    with pytest.raises(DataError, match=r"subject 1: the trunk in .*P01_static\.c3d points along the lab's \+y axis, "
                                        r"\d+ deg from the declared up \(lab.up: '\+z', tolerance "
                                        r"dataset.posture.max_tilt_deg=45\): set lab.up: '\+y' in .*y_up\.yaml"):
        run_stage("synth", _overrides(tmp_path, "y_up", folder, markerset), tmp_path / "run")
    assert not list((tmp_path / "raw").rglob("markers.parquet"))  # no dataset, not even half of one


def test_without_static_trials_the_stillest_window_builds_the_model(imported: dict) -> None:
    """The window is each subject's stillest second (the trials' still start); its joints are the static trial's.

    The two marker models differ only by the camera noise averaged over each posture (100 and 150
    frames of 0.2 mm noise: some 0.1 mm in the layouts) and by the pose each was measured in; calibration
    then fits the same trials. The shoulder and elbow angles agree to well under 1e-3 rad. Pronation
    (q5) and the wrist (q6, q7) agree less closely: pronation and the forearm's and hand's cluster
    angles about their long axes are told apart only by the wrist's bending, to second order, so the
    two models' noise moves calibration along that direction by a few 1e-3 rad at most.
    """
    manifest = read_manifest(imported["no_static"].raw_dir)
    window = manifest["still_windows"]["1"]
    assert window["file"] in ("P01_reach_1.c3d", "P01_drink_1.c3d")
    assert window["n_frames"] == 100 and window["length_s"] == 1.0
    assert 0 <= window["first_frame"] <= 150 - 100 and window["max_speed_mm_s"] < 50.0
    assert "static.parquet" in {p.name for p in imported["no_static"].raw_dir.iterdir()}
    ours, theirs = _joints(imported["no_static"]), _joints(imported["z_up"])
    np.testing.assert_array_equal(ours[:, :4], theirs[:, :4])
    difference = np.abs(ours[:, 4:] - theirs[:, 4:]).max(axis=0)
    assert difference[:4].max() < 1e-3 and difference.max() < 5e-3, difference


def test_no_still_window_names_the_subject_and_the_key(tmp_path: Path) -> None:
    folder = write_cluster_lab(tmp_path / "files", static=False, n_rest=30)  # moving from the first second
    markerset = tmp_path / "lab.yaml"
    markerset.write_text(yaml.safe_dump(markerset_doc(static=False)))
    with pytest.raises(DataError, match=r"subject 1: no still window for the cluster model \(.*lab\.yaml has no "
                                        r"files.static\): the stillest 1 s of its trials \(P01_\w+_1\.c3d, frames "
                                        r"\d+-\d+\) has a marker moving at \d+\.\d mm/s, above "
                                        r"dataset.posture.max_speed_mm_s=50; raise dataset.posture.max_speed_mm_s"):
        run_stage("synth", _overrides(tmp_path, "moving", folder, markerset), tmp_path / "run")
    # A shorter window fits in the still start.
    run_stage("synth", _overrides(tmp_path, "moving", folder, markerset, "dataset.posture.window_s=0.25"),
              tmp_path / "run2")


def _phase_space_lab(folder: Path, lab: tuple[str, str], gappy_plate: bool = False) -> Path:
    """One Phase Space trial (the synthetic arm and chest plate, testkit/arm_synthetic.py) in a lab of these axes."""
    rng = np.random.default_rng(3)
    model = RigidSupportMarkerModel()
    trial = make_trial(rng, model, subject_params(rng), (1, 9, 1), n_frames=200, occlusion=0.0)
    markers = np.concatenate([trial.arm_lab_mm, trial.chest_lab_mm], axis=1)
    if gappy_plate:
        markers[::50, len(model.marker_names)] = np.nan  # a plate marker lost every 0.5 s: no still second
    path = folder / "S01" / "S01_T09_R1.c3d"
    path.parent.mkdir(parents=True)
    write_c3d(path, 100.0, (*model.marker_names, *CHEST_MARKER_NAMES),
              np.einsum("ij,nmj->nmi", lab_rotation(*lab).T, markers))
    return folder


@pytest.mark.parametrize("gappy_plate", [False, True])
def test_a_chest_plate_is_checked_too(tmp_path: Path, gappy_plate: bool) -> None:
    """Rigid supports need no static trial; the plate's up axis (its stillest second, or else its mean) is checked."""
    folder = _phase_space_lab(tmp_path / "files", ("+y", "+x"), gappy_plate)
    overrides = data_overrides(tmp_path, name="ps") + [
        "dataset.source=recorded", "dataset.subjects=[1]", "dataset.tasks=[9]", "dataset.reps=1", "rerun=off",
        f"dataset.recorded_dir={folder}"]
    with pytest.raises(DataError, match=r"subject 1: the trunk in .*S01_T09_R1\.c3d points along the lab's \+y axis.*"
                                        r"set lab.up: '\+y' in .*phase_space\.yaml"):
        run_stage("synth", [*overrides, "dataset.markerset=phase_space"], tmp_path / "run")
    declared = tmp_path / "phase_space_y_up.yaml"
    doc = yaml.safe_load((MARKERSET_DIR / "phase_space.yaml").read_text()) | {"lab": {"up": "+y", "forward": "+x"}}
    declared.write_text(yaml.safe_dump(doc))
    _, ctx = run_stage("synth", [*overrides, f"dataset.markerset={declared}"], tmp_path / "run2")
    manifest = read_manifest(ctx.raw_dir)
    assert manifest["lab"]["trunk_tilt_deg"]["1"] < 10.0
    assert ("still_windows" in manifest) != gappy_plate and not (ctx.raw_dir / "static.parquet").exists()


@pytest.mark.parametrize(("key", "value", "message"), [
    ("max_tilt_deg", 90, r"dataset.posture.max_tilt_deg must be in \(0, 90\) deg"),
    ("window_s", 0.1, r"dataset.posture.window_s must be >= 0.2 s"),
    ("max_speed_mm_s", 0, r"dataset.posture.max_speed_mm_s must be > 0"),
])
def test_posture_keys_are_checked_at_start_up(tmp_path: Path, key: str, value: float, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        check_start_up("synth", [*data_overrides(tmp_path), f"dataset.posture.{key}={value}"])
