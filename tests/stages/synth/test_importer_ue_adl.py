"""Import of the recorded UE-ADL Vicon trials through conf/markerset/ue_adl.yaml (pipeline.stages.synth.importer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.core.artifacts.raw import read_manifest, read_subject_trials
from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.stages.synth import importer
from pipeline.stages.synth.formats import read_vicon_trajectories
from testkit.pipeline_helpers import REPO, data_overrides, run_stage

UE_ADL = REPO.parent / "shared" / "data" / "ue_adl"
pytestmark = pytest.mark.skipif(not UE_ADL.exists(), reason="shared/data/ue_adl not present")
MARKERSET = load_markerset(MARKERSET_DIR / "ue_adl.yaml")


def test_reads_a_vicon_trajectories_export() -> None:
    trial = read_vicon_trajectories(UE_ADL / "ADL001" / "ADL001DR1.csv")
    assert trial.rate_hz == 100.0
    assert trial.marker_names[:2] == ("RSHO1", "RSHO2")
    assert set(MARKERSET.trial_markers) <= set(trial.marker_names)
    # First data row of the file: RSHO1 at (127.093002, -276.935394, 354.727570) mm.
    np.testing.assert_allclose(trial.markers_mm[0, 0], [127.093002, -276.935394, 354.727570])
    assert trial.markers_mm.shape == (770, len(trial.marker_names), 3)


def test_malformed_file_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "ADL001DR1.csv"
    bad.write_text("Something else\n100\n")
    with pytest.raises(DataError, match=f"{bad}: line 1"):
        read_vicon_trajectories(bad)
    text = (UE_ADL / "ADL001" / "ADL001DR1.csv").read_text(encoding="utf-8-sig").splitlines()
    text[7] = text[7].replace(text[7].split(",")[3], "oops", 1)
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(DataError, match="non-numeric"):
        read_vicon_trajectories(bad)


def shipped_participants() -> list[int]:
    """The participant numbers of the shipped folders (ADL001 -> 1), whatever their count."""
    return sorted(int(p.name[3:]) for p in UE_ADL.glob("ADL[0-9][0-9][0-9]") if p.is_dir())


def test_every_shipped_participant_has_a_static_and_the_right_arm_trials() -> None:
    present = shipped_participants()
    assert present[:2] == [1, 2]
    selection = importer.check_selection(UE_ADL, MARKERSET, present, [9, 12, 17, 18], 5)
    assert sorted(selection.statics) == present
    assert len(selection.trials) == len(present) * 4 * 5


def test_selection_errors_name_what_is_missing(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"dataset.tasks \[1\] have no recording in the task map of .*ue_adl\.yaml"):
        importer.check_selection(UE_ADL, MARKERSET, [1], [1], 1)
    present = shipped_participants()
    absent = max(present) + 1
    with pytest.raises(ConfigError, match=rf"subject\(s\) \[{absent}\] of dataset.subjects have no trial under "
                                          r"dataset.recorded_dir=.*ue_adl: no recording within"):
        importer.check_selection(UE_ADL, MARKERSET, [absent], [12], 1)
    # A participant whose folder is there but lacks one trial file: the trials that exist, the other reported.
    folder = tmp_path / "ue_adl" / "ADL002"
    folder.mkdir(parents=True)
    for source in (UE_ADL / "ADL002").iterdir():
        if source.name != "ADL002DR3.csv":
            (folder / source.name).symlink_to(source)
    selection = importer.check_selection(tmp_path / "ue_adl", MARKERSET, [2], [12], 5)
    assert list(selection.trials) == [(2, 12, r) for r in (1, 2, 4, 5)] and selection.missing == ((2, 12, 3),)
    with pytest.raises(ConfigError, match=r"dataset.trials names trial\(s\) \(2, 12, 3\) \(subject, task, rep\) that "
                                          r"dataset.recorded_dir=.* does not record"):
        importer.check_selection(tmp_path / "ue_adl", MARKERSET, [2], [12], 5, [(2, 12, 1), (2, 12, 3)])
    with pytest.raises(ConfigError, match=r"dataset.reps=6: .* repetitions \(trials\) 1-5"):
        importer.check_selection(UE_ADL, MARKERSET, [1], [12], 6)


def test_stage_imports_trials_in_the_raw_layout(tmp_path: Path) -> None:
    overrides = data_overrides(tmp_path, name="rec") + [
        "dataset=ue_adl", "dataset.name=rec", "dataset.subjects=[2]", "dataset.tasks=[12,9]", "dataset.reps=2",
    ]
    _, ctx = run_stage("synth", overrides, tmp_path / "run")
    manifest = read_manifest(ctx.raw_dir)
    assert manifest["source"] == "recorded" and manifest["marker_model"] == "cluster"
    assert manifest["marker_set"] == MARKERSET.to_dict()
    assert manifest["n_trials"] == 4
    trials = read_subject_trials(ctx.raw_dir, 2)
    assert [t.key for t in trials] == [(2, 9, 1), (2, 9, 2), (2, 12, 1), (2, 12, 2)]
    direct = read_vicon_trajectories(UE_ADL / "ADL002" / "ADL002DR1.csv")
    np.testing.assert_allclose(trials[2].select(MARKERSET.arm_markers), direct.select(MARKERSET.arm_markers), rtol=1e-6)
    assert (ctx.raw_dir / "static.parquet").exists()
    assert (ctx.run_dir / "synth.rrd").exists()


def test_a_marker_set_without_a_model_is_refused_clearly(tmp_path: Path) -> None:
    import json

    from pipeline.core.vocabulary.errors import DataError as Refused

    overrides = data_overrides(tmp_path, name="rec") + [
        "dataset=ue_adl", "dataset.name=rec", "dataset.subjects=[1]", "dataset.tasks=[12]", "dataset.reps=1",
        "rerun=off",
    ]
    _, ctx = run_stage("synth", overrides, tmp_path / "run")
    manifest_path = ctx.raw_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["marker_model"] = "skin_markers_v2"
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(Refused, match="marker model is 'skin_markers_v2', for which no marker model is plugged in"):
        run_stage("calibrate", overrides, tmp_path / "run-cal")
