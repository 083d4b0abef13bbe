"""The seam between the runner and the stages: the Stage protocol, the raw stage's spec, the missing-input hints."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from pipeline import runner
from pipeline.config import resolve_config
from pipeline.core.artifacts.calibration import calibration_path
from pipeline.core.artifacts.joints import joints_folder
from pipeline.core.runs.context import RunContext
from pipeline.core.vocabulary.errors import MissingInputError
from pipeline.stages import RAW_STAGE, STAGE_FUNCTIONS, STAGES, Stage, StageSpec
from testkit.pipeline_helpers import compose_config, context_for, data_overrides, write_stage_output


def test_the_protocol_lists_the_functions_load_checks() -> None:
    members = {name for name in vars(Stage) if not name.startswith("_")}
    assert members == set(STAGE_FUNCTIONS)


@pytest.mark.parametrize("spec", STAGES, ids=[s.name for s in STAGES])
def test_every_stage_module_defines_the_whole_protocol(spec: StageSpec) -> None:
    stage: Stage = spec.load()
    for name in STAGE_FUNCTIONS:
        assert callable(getattr(stage, name)), f"{spec.module} lacks {name}"


def test_the_stage_modules_are_stages_to_the_type_checker() -> None:
    """mypy checks these assignments against the protocol (a module is an implementation of it)."""
    from pipeline.stages.calibrate import stage as calibrate
    from pipeline.stages.evaluate import stage as evaluate
    from pipeline.stages.fpca import stage as fpca
    from pipeline.stages.identify import stage as identify
    from pipeline.stages.normalize import stage as normalize
    from pipeline.stages.plan import stage as plan
    from pipeline.stages.synth import stage as synth

    stages: list[Stage] = [synth, calibrate, identify, normalize, fpca, plan, evaluate]
    assert stages == [spec.load() for spec in STAGES]


def test_a_module_without_a_protocol_function_fails_naming_both(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "half_stage.py").write_text(
        "def validate(cfg): pass\n"
        "def settings(cfg): return {}\n"
        "def upstream(cfg): return ()\n"
        "def inputs(cfg, ctx): return []\n"
        "def run(cfg, ctx): pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    with pytest.raises(TypeError, match=r"stage module half_stage \(stage 'half'\) defines no finish\(\)"):
        StageSpec("half", "a stage without finish", "half_stage").load()


def test_what_sets_the_raw_stage_apart_is_its_spec(tmp_path: Path) -> None:
    """synth writes the raw dataset, keeps its recording apart (no rerun settings in its output.json); the runner
    never names it."""
    assert [s.name for s in STAGES if s.writes_raw] == [RAW_STAGE.name] == ["synth"]
    assert [s.name for s in STAGES if s.recording_apart] == ["synth"]
    assert '"synth"' not in Path(runner.__file__).read_text()
    cfg = resolve_config(compose_config(["+stage=calibrate", *data_overrides(tmp_path)]))
    ctx = RunContext.from_config(cfg, tmp_path / "run")
    outputs = runner.stage_outputs(cfg, ctx, ["calibrate"])
    assert outputs["synth"].folder.parent == ctx.dataset_dir and "rerun" not in outputs["synth"].description
    assert outputs["calibrate"].folder.parent == ctx.processed_dir / "calibrate"
    assert "rerun" in outputs["calibrate"].description


class _Started(Exception):
    """Raised as the first stage starts work: the start-up checks are behind."""


def _start(name: str) -> None:
    raise _Started(name)


def _start_up(stage: str, tmp_path: Path, made: dict[str, list[str]]) -> None:
    """Run ``+stage=<stage>`` up to its first stage's start, the outputs of ``made`` in place (complete, with the
    files named), nothing else."""
    cfg = compose_config([f"+stage={stage}", *data_overrides(tmp_path)])
    ctx = context_for(cfg, tmp_path / "run")

    def write(files: list[str]):
        def into(folder: Path) -> None:
            for name in files:
                if name.endswith("/"):
                    (folder / name).mkdir()
                else:
                    (folder / name).write_bytes(b"")
        return into

    for name, files in made.items():
        write_stage_output(ctx, name, write(files))
    runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=_start)


JOINTS = joints_folder(Path()).name + "/"
CALIBRATION = calibration_path(Path()).name


def test_evaluate_without_the_identified_joints_names_identify(tmp_path: Path) -> None:
    with pytest.raises(MissingInputError, match=r"'evaluate' needs the identify output .* \+stage=identify`"):
        _start_up("evaluate", tmp_path, {})
    with pytest.raises(MissingInputError, match=rf"'evaluate' needs \S*{JOINTS[:-1]}; run `python -m pipeline "
                                                r"\+stage=identify` first") as error:
        _start_up("evaluate", tmp_path, {"identify": [], "calibrate": [CALIBRATION]})
    assert "plan" not in str(error.value)


def test_evaluate_without_the_calibration_names_calibrate(tmp_path: Path) -> None:
    with pytest.raises(MissingInputError, match=r"'evaluate' needs the calibrate output .* \+stage=calibrate`"):
        _start_up("evaluate", tmp_path, {"identify": [JOINTS]})
    with pytest.raises(MissingInputError, match=rf"'evaluate' needs \S*{CALIBRATION}; run `python -m pipeline "
                                                r"\+stage=calibrate` first") as error:
        _start_up("evaluate", tmp_path, {"identify": [JOINTS], "calibrate": []})
    assert "plan" not in str(error.value)


def test_evaluate_without_either_file_names_both_writers_in_pipeline_order(tmp_path: Path) -> None:
    with pytest.raises(MissingInputError, match=r"\+stage=\[calibrate,identify\]` first"):
        _start_up("evaluate", tmp_path, {"identify": [], "calibrate": []})


@pytest.mark.parametrize(("stage", "made"), [("calibrate", {}), ("identify", {"calibrate": [CALIBRATION]})])
def test_a_stage_without_the_raw_dataset_names_synth(tmp_path: Path, stage: str, made: dict[str, list[str]]) -> None:
    with pytest.raises(MissingInputError, match=rf"'{stage}' needs \S*manifest.json, \S*markers.parquet; "
                                                r"run `python -m pipeline \+stage=synth` first"):
        _start_up(stage, tmp_path, made)


def test_a_missing_file_of_no_stage_says_so(tmp_path: Path) -> None:
    """A basis named by hand (plan.basis) is no stage's output: no stage to run for it."""
    basis = tmp_path / "my-basis"
    basis.mkdir()
    (basis / "basis.parquet").write_bytes(b"")  # validate checks this one; the variances are missing
    cfg = compose_config(["+stage=plan", f"plan.basis={basis}", *data_overrides(tmp_path)])
    with pytest.raises(MissingInputError, match=r"'plan' needs \S*variance.parquet, which is no stage's output"):
        runner.run(cfg, RunContext.from_config(cfg, tmp_path / "run"), on_start=_start)
