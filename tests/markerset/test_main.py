"""The command line ``python -m pipeline.markerset`` (check's report and exit codes, template's errors)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.core.markers.markerset import MarkerSet
from pipeline.markerset.__main__ import main


def test_the_report_and_the_command_line(lab: tuple[Path, MarkerSet], capsys: pytest.CaptureFixture) -> None:
    folder, mset = lab
    assert main(["check", str(folder), "--markerset", mset.source, "--subjects", "1", "--tasks", "9"]) == 0
    text = capsys.readouterr().out
    for heading in ("## Files matched (10)", "## Files ignored (3)", "## Roles per file", "## Visible share",
                    "## Lab axes (lab.up: '+z')", "## Selection", "## Verdict"):
        assert heading in text, heading
    assert "| P01_reach_1L.c3d | files.keep | files.keep.side: '' (this file: 'L') |" in text
    assert "subjects [1], tasks [9], reps 2 (from the matched files: reps; given: subjects, tasks)" in text
    assert "| 1 | 9 (Pointing straight ahead (outstretched arm)) | 1, 2 | P01_static.c3d |" in text
    assert "| P02_drink_2.c3d | " in text and "| 75.0 |" in text
    assert text.rstrip().endswith("The import would run.")
    assert main(["check", str(folder), "--markerset", str(folder / "nowhere.yaml")]) == 2
    assert "no marker-set file" in capsys.readouterr().err


def test_the_template_command_names_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["template", str(tmp_path / "none.c3d")]) == 2
    assert "none.c3d: no such recording" in capsys.readouterr().err


def test_a_bad_id_list_is_refused(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["check", ".", "--markerset", "ue_adl", "--subjects", "one"])
    assert "'one': give ids as 1,2,5-7" in capsys.readouterr().err


def test_named_trials_on_the_command_line(lab: tuple[Path, MarkerSet], capsys: pytest.CaptureFixture) -> None:
    folder, mset = lab
    assert main(["check", str(folder), "--markerset", mset.source, "--trial", "2,12,2", "--trial", "1,9,1"]) == 0
    text = capsys.readouterr().out
    assert "trials named: (2, 12, 2), (1, 9, 1)" in text and "2 trial(s), 2 static trial(s)." in text
    with pytest.raises(SystemExit):
        main(["check", str(folder), "--markerset", mset.source, "--trial", "2,12"])
    assert "give a trial as SUBJECT,TASK,REP" in capsys.readouterr().err
