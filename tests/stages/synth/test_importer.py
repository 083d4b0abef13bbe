"""Which files a recorded dataset imports (pipeline.stages.synth.importer), and the start-up errors a lab meets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.core.markers.markerset import MARKERSET_DIR, load_markerset
from pipeline.core.vocabulary.errors import ConfigError, DataError
from pipeline.stages.synth import importer
from pipeline.stages.synth.formats import write_c3d, write_trc
from testkit.pipeline_helpers import STARTUP_ERRORS, check_start_up, data_overrides

PHASE_SPACE = load_markerset(MARKERSET_DIR / "phase_space.yaml")
UE_ADL = load_markerset(MARKERSET_DIR / "ue_adl.yaml")


def _recording(path: Path, names: tuple[str, ...], n_frames: int = 5) -> None:
    """A small C3D with ``names`` spread over a few hundred mm."""
    rng = np.random.default_rng(len(names))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_c3d(path, 100.0, names, rng.uniform(-300.0, 300.0, (n_frames, len(names), 3)))


def _phase_space_folder(root: Path, subjects=(1, 2), tasks=(9, 12), reps=(1,)) -> Path:
    for s in subjects:
        for t in tasks:
            for r in reps:
                _recording(root / f"S{s:02d}" / f"S{s:02d}_T{t:02d}_R{r}.c3d", PHASE_SPACE.trial_markers)
    return root


def test_files_are_found_by_their_names(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    (folder / "export.json").write_text("{}")  # not a recording: never considered
    (folder / "S01" / "notes.txt").write_text("calibrated 9:00")
    selection = importer.check_selection(folder, PHASE_SPACE, [2], [12, 9], 1)
    assert [tuple(k) for k in selection.trials] == [(2, 12, 1), (2, 9, 1)]  # in selection order
    assert selection.trials[(2, 9, 1)] == folder / "S02" / "S02_T09_R1.c3d" and selection.statics == {}
    importer.check_labels(selection, PHASE_SPACE)


def test_files_that_match_no_pattern_are_listed(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    _recording(folder / "S01" / "S01-T09-R2.c3d", PHASE_SPACE.trial_markers)
    (folder / "summary.CSV").write_text("subject,height\n1,1.8\n")
    with pytest.raises(ConfigError, match=r"phase_space\.yaml: 2 file\(s\) under dataset.recorded_dir=.*lab match no "
                                          r"file pattern \(files.trial .*; files.ignore for files that are not "
                                          r"recordings\): S01/S01-T09-R2.c3d, summary.CSV"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 1)


def test_trc_files_are_matched_like_c3d(tmp_path: Path) -> None:
    folder = tmp_path / "lab"
    rng = np.random.default_rng(3)
    for s in (1, 2):
        path = folder / f"S{s:02d}" / f"S{s:02d}_T09_R1.trc"
        path.parent.mkdir(parents=True)
        write_trc(path, 100.0, PHASE_SPACE.trial_markers, rng.uniform(-300.0, 300.0, (5, 20, 3)))
    selection = importer.check_selection(folder, PHASE_SPACE, [1, 2], [9], 1)
    assert [p.name for p in selection.trials.values()] == ["S01_T09_R1.trc", "S02_T09_R1.trc"]
    importer.check_labels(selection, PHASE_SPACE)  # the labels come from the TRC header
    write_trc(folder / "S01" / "S01_T09_R1_filtered.TRC", 100.0, PHASE_SPACE.trial_markers,
              rng.uniform(-300.0, 300.0, (5, 20, 3)))
    with pytest.raises(ConfigError, match=r"1 file\(s\) under dataset.recorded_dir=.*lab match no file pattern "
                                          r".*: S01/S01_T09_R1_filtered.TRC"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 1)
    (folder / "S01" / "S01_T09_R1_filtered.TRC").unlink()
    _recording(folder / "S01" / "S01_T09_R1.c3d", PHASE_SPACE.trial_markers)
    with pytest.raises(DataError, match=r"both .*lab/S01/S01_T09_R1.c3d and .*lab/S01/S01_T09_R1.trc are trial "
                                        r"\(1, 9, 1\): keep one"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 1)


def test_a_task_label_outside_the_task_map_is_named(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    _recording(folder / "S01" / "S01_T31_R1.c3d", PHASE_SPACE.trial_markers)
    with pytest.raises(ConfigError, match=r"1 file\(s\) under .* cannot be imported: S01/S01_T31_R1.c3d "
                                          r"\(S01_T31_R1.c3d: task label '31' is not in the task map"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 1)


def test_two_files_for_one_trial_are_named(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    _recording(folder / "S01_T09_R1.c3d", PHASE_SPACE.trial_markers)
    with pytest.raises(DataError,
                       match=r"both .*lab/S01/S01_T09_R1.c3d and .*lab/S01_T09_R1.c3d are trial \(1, 9, 1\)"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 1)


def test_absent_trials_and_folder_name_the_key(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    with pytest.raises(ConfigError, match=r"subject\(s\) \[3\] of dataset.subjects have no trial under "
                                          r"dataset.recorded_dir=.*lab: no recording within dataset.tasks=\[9\] and "
                                          r"dataset.reps=1 \(subjects with recordings: \[1, 2\]\)"):
        importer.check_selection(folder, PHASE_SPACE, [3], [9], 1)
    with pytest.raises(ConfigError, match=r"dataset.reps=2: the recordings in .* have repetitions \(trials\) 1-1"):
        importer.check_selection(folder, PHASE_SPACE, [1], [9], 2)
    with pytest.raises(ConfigError, match=r"dataset.recorded_dir=.*nowhere: no such folder"):
        importer.check_selection(tmp_path / "nowhere", PHASE_SPACE, [1], [9], 1)


def test_a_missing_static_trial_is_named(tmp_path: Path) -> None:
    folder = tmp_path / "ue"
    _recording(folder / "ADL001" / "ADL001DR1.c3d", UE_ADL.trial_markers)
    _recording(folder / "ADL002" / "ADL002DR1.c3d", UE_ADL.trial_markers)
    _recording(folder / "ADL002" / "ADL002_static.c3d", UE_ADL.static_markers)
    assert (importer.check_selection(folder, UE_ADL, [2], [12], 1).statics
            == {2: folder / "ADL002" / "ADL002_static.c3d"})
    with pytest.raises(ConfigError, match=r"no static trial for subject\(s\) \[1\] under dataset.recorded_dir=.*: the "
                                          r"cluster model of .*ue_adl\.yaml is built from each subject's static trial, "
                                          r"a file matching files.static .* "
                                          r"\(static trials found for subjects \[2\]\)"):
        importer.check_selection(folder, UE_ADL, [1, 2], [12], 1)


def test_labels_missing_from_some_files_are_listed_per_file(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    short = folder / "S02" / "S02_T12_R1.c3d"
    _recording(short, tuple(n for n in PHASE_SPACE.trial_markers if n not in ("hand_4", "chest_2")))
    selection = importer.check_selection(folder, PHASE_SPACE, [1, 2], [9, 12], 1)
    with pytest.raises(DataError, match=rf"1 recording\(s\) lack label\(s\) that .*phase_space\.yaml names: {short}: "
                                        r"hand_4 \(segments.hand.markers\), chest_2 \(trunk.markers\)"):
        importer.check_labels(selection, PHASE_SPACE)


def test_labels_no_recording_has_are_listed_against_the_marker_set_file(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    doc = yaml.safe_load((MARKERSET_DIR / "phase_space.yaml").read_text())
    doc["segments"]["hand"]["markers"][3] = "hand_tip"
    doc["extra_markers"] = ["index_tip"]
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(doc))
    mine = load_markerset(path)
    selection = importer.check_selection(folder, mine, [1], [9, 12], 1)
    with pytest.raises(ConfigError, match=rf"{path} names label\(s\) that no selected recording has: hand_tip "
                                          r"\(segments.hand.markers\), index_tip \(extra_markers\)"):
        importer.check_labels(selection, mine)


# --- start-up: the keys ------------------------------------------------------------------------------------------


def _recorded(tmp_path: Path, *extra: str) -> list[str]:
    return data_overrides(tmp_path, name="lab") + ["dataset.source=recorded", "dataset.subjects=[1]",
                                                   "dataset.tasks=[9]", "dataset.reps=1", *extra]


def test_start_up_names_the_recorded_dir_and_markerset_keys(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    check_start_up("synth", _recorded(tmp_path, f"dataset.recorded_dir={folder}", "dataset.markerset=phase_space"))
    with pytest.raises(ConfigError, match=r"dataset.recorded_dir must name the folder of the recordings"):
        check_start_up("synth", _recorded(tmp_path, "dataset.markerset=phase_space"))
    with pytest.raises(ConfigError, match=r"dataset.markerset must name the marker-set file"):
        check_start_up("synth", _recorded(tmp_path, f"dataset.recorded_dir={folder}"))
    with pytest.raises(ConfigError, match=r"dataset.markerset='qualisys': no marker-set file"):
        check_start_up("synth", _recorded(tmp_path, f"dataset.recorded_dir={folder}", "dataset.markerset=qualisys"))
    with pytest.raises(ConfigError, match=r"synth.export=c3d exports the synthetic dataset"):
        check_start_up("synth", _recorded(tmp_path, f"dataset.recorded_dir={folder}", "dataset.markerset=phase_space",
                                          "synth.export=c3d"))


def test_a_misnamed_folder_key_is_refused_with_the_right_key(tmp_path: Path) -> None:
    folder = _phase_space_folder(tmp_path / "lab")
    keys = ["dataset.markerset=phase_space", f"dataset.recorded_dir={folder}"]
    with pytest.raises(STARTUP_ERRORS, match="dataset.root"):  # Hydra: not a key (it suggests +dataset.root)
        check_start_up("synth", _recorded(tmp_path, *keys, f"dataset.root={folder}"))
    with pytest.raises(ConfigError, match=r"dataset.root is not a key of the configuration \(the folder of the "
                                          r"recordings is dataset.recorded_dir"):
        check_start_up("synth", _recorded(tmp_path, *keys, f"+dataset.root={folder}"))
    with pytest.raises(ConfigError,
                       match=r"dataset.repss is not a key of the configuration \(did you mean dataset.reps\?\)"):
        check_start_up("synth", _recorded(tmp_path, *keys, "+dataset.repss=2"))


def test_without_static_trials_the_trials_must_hold_the_landmarks(tmp_path: Path) -> None:
    """A cluster set without files.static builds its model from the trials, so they need the landmarks."""
    doc = yaml.safe_load((MARKERSET_DIR / "ue_adl.yaml").read_text())
    del doc["files"]["static"]
    path = tmp_path / "no_static.yaml"
    path.write_text(yaml.safe_dump(doc))
    mine = load_markerset(path)
    folder = tmp_path / "ue"
    _recording(folder / "ADL001DR1.c3d", UE_ADL.trial_markers)
    selection = importer.check_selection(folder, mine, [1], [12], 1)  # no static trial asked for
    assert selection.statics == {} and importer.posture_from_trials(mine)
    with pytest.raises(ConfigError, match=rf"{path} names label\(s\) that no selected recording has: RGTH "
                                          r"\(landmarks.greater_tubercle\), RLEP \(landmarks.lateral_epicondyle\)"):
        importer.check_labels(selection, mine)
    _recording(folder / "ADL001DR1.c3d", UE_ADL.static_markers)
    importer.check_labels(selection, mine)


def test_no_window_of_visible_markers_names_the_subject_and_the_key(tmp_path: Path) -> None:
    from pipeline.config.dataset import PostureConfig

    doc = yaml.safe_load((MARKERSET_DIR / "ue_adl.yaml").read_text())
    del doc["files"]["static"]
    path = tmp_path / "no_static.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(DataError, match=r"subject 3: no trial has 1 s in which every marker of \['RUAR1', .*'RHAN4', "
                                        r"'STRN', .*'RSPU'\] is visible, for the still posture of the cluster "
                                        r"model \(.*no_static.yaml has no files.static\); shorten "
                                        r"dataset.posture.window_s or give static trials"):
        importer.check_still(3, None, load_markerset(path), PostureConfig())
