"""Stage runner: which stages run, in which order, what each needs first, and the stage cache.

A stage is a module with these functions (the :class:`~pipeline.stages.Stage` protocol,
checked by :meth:`~pipeline.stages.StageSpec.load`):

* ``validate(cfg) -> None``: check what the typed config cannot check alone;
  raise :class:`~pipeline.core.vocabulary.errors.ConfigError` naming the key. Called for
  every stage of the run at start-up, before any work.
* ``settings(cfg) -> dict``: the stage's own resolved settings, everything
  that changes its output (the output key is computed from it).
* ``upstream(cfg) -> tuple``: the stages it reads for this config (most return
  their :attr:`~pipeline.stages.StageSpec.reads`; plan none with a hand-named basis).
* ``inputs(cfg, ctx) -> list[Path]``: the files it reads, each in the output
  folder of an upstream stage; checked before it runs when no stage of this
  run produces them, and a missing one names the stage whose folder it is in.
* ``run(cfg, ctx) -> None``: do the work, reading earlier outputs from
  ``ctx.stage_dir(<stage>)`` and writing into ``ctx.out_dir`` (and run files
  into ``ctx.run_dir``).
* ``finish(cfg, ctx) -> None``: called once the output is in place,
  computed or reused, for what depends on more than the stage's settings
  (synth: the C3D export beside the dataset, its Rerun recording); most do nothing.

What sets a stage apart is in its :class:`~pipeline.stages.StageSpec`, never its name:
the stage that writes the raw dataset (``writes_raw``: synth) writes into
``data/raw/<dataset>/<key>/``, every other stage into
``<processed>/<stage>/<key>/``, where the key hashes the stage's settings, the
keys of the outputs it reads, the stage's format version, the code that
computes it and the versions of the libraries it computes with
(:func:`pipeline.core.runs.code_version.library_versions`). A stage whose output
for the key is already there and whole (every file it was written with is
there with the bytes its checksum in ``output.json`` says, every manifest
checks out: :meth:`~pipeline.core.runs.store.StageOutput.problems`) is not
recomputed: the log says so and names the key, and its run files
(recordings, figures, summaries, plan reports) are copied into this run's
folder. A damaged one is recomputed (the log names each damaged file, the
checksum expected and the one found). ``cache.enabled=false`` or
``cache.force=[<stage>]`` recompute on demand; a recomputed output replaces
the one in the keyed folder. Before a stage computes, each output it reads
that this run did not compute or verify is verified (once per run): a
damaged one is an error naming the stage to rerun.
``<processed>/<stage>/<tag>`` (the selection tag, e.g. ``all``) is an alias
of the newest key, ``data/raw/<dataset>/latest`` that of the newest raw
dataset of the name, and the run's ``outputs.json`` lists the key and folder
of every stage it ran or reused.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, replace
from functools import cache
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from pipeline.config import Config, resolve_config
from pipeline.core.artifacts.raw import LATEST, dataset_lock, holds_unkeyed_dataset
from pipeline.core.artifacts.rejections import rejected_file
from pipeline.core.io.files import (
    clean_stale_temporaries,
    disk_full_error,
    is_disk_full,
    link_or_copy,
    read_json,
    write_json,
)
from pipeline.core.io.locks import exclusive_lock
from pipeline.core.runs import rrlog
from pipeline.core.runs.code_version import library_versions, stage_code_version
from pipeline.core.runs.context import RUN_FILES, RunContext, dataset_selection
from pipeline.core.runs.store import PARTIAL_PREFIX, StageOutput, move_aside, output_key, point_alias
from pipeline.core.vocabulary.errors import ConfigError, DataError, MissingInputError, PipelineError
from pipeline.stages import RAW_STAGE, STAGE_NAMES, STAGES, Stage, StageSpec

log = logging.getLogger(__name__)

#: Each stage's spec by name.
_SPECS = {spec.name: spec for spec in STAGES}


def stages_to_run(name: str) -> list[StageSpec]:
    """The stages selected by ``+stage=<name>`` or ``+stage=[<name>,...]``, in pipeline order.

    ``name`` is comma-separated; ``all`` is every stage.
    """
    names = [n.strip() for n in name.split(",")]
    unknown = [n for n in names if n != "all" and n not in STAGE_NAMES]
    if unknown:
        raise ConfigError(f"unknown stage {unknown[0]!r}; choose one of: all, {', '.join(STAGE_NAMES)}")
    return [spec for spec in STAGES if "all" in names or spec.name in names]


def writers_of(paths: Iterable[Path], stages: Iterable[str], outputs: dict[str, StageOutput]) -> list[str]:
    """The stages among ``stages`` whose output folders hold ``paths``, in pipeline order.

    A stage's ``inputs`` are files in the output folders of the stages it reads
    (its ``upstream``): the folder a missing file would be in names the stage
    to run for it (the raw dataset's: synth; the calibration's: calibrate).
    """
    paths = list(paths)
    holding = {name for name in stages if any(p.is_relative_to(outputs[name].folder) for p in paths)}
    return [name for name in STAGE_NAMES if name in holding]


def _clean_stale_temporaries(ctx: RunContext) -> None:
    """Remove what killed runs left half-written under the raw and processed roots (never a live run's)."""
    for root in (ctx.dataset_dir.parent, ctx.processed_dir.parent):
        for path in clean_stale_temporaries(root):
            log.info("removed %s, left by a run that is no longer running", path)


PACKAGE = Path(__file__).resolve().parent
#: The file of a ``.partial-<key>/`` folder naming the upstream outputs (their fingerprints) its results came from.
PARTIAL_INPUTS = "inputs.json"


@cache
def code_version(stage: str) -> str:
    """Hash of the code a stage's output depends on: its package and the package modules it imports.

    Part of every output key, so an output computed by other code is never
    reused as if these settings had made it. The files are the stage
    package's own and the closure of its ``pipeline.*`` imports, lazy ones
    included (:func:`pipeline.core.runs.code_version.stage_files`): an edit to
    another stage or to a core module the stage does not import keeps its
    outputs valid. Computed once per process.
    """
    return stage_code_version(PACKAGE, stage)


def stage_outputs(cfg: Config, ctx: RunContext, names: list[str]) -> dict[str, StageOutput]:
    """The output (key and folder) of each named stage, of every stage it reads and of the raw dataset, for ``cfg``.

    The raw dataset (the output of the stage that writes it, :data:`~pipeline.stages.RAW_STAGE`)
    is ``<ctx.dataset_dir>/<key>`` (:attr:`RunContext.raw_dir`); the others are
    ``<ctx.processed_dir>/<stage>/<key>``. The ``rerun.*`` settings are not in the keys (the
    data does not depend on them, and a key is an input of every later stage's), but each
    output's ``output.json`` records them, since its folder holds the stage's recording
    (:func:`_recorded_otherwise`), unless the stage keeps its recording apart.
    """
    outputs: dict[str, StageOutput] = {}

    def resolve(name: str) -> StageOutput:
        if name not in outputs:
            spec = _SPECS[name]
            stage = spec.load()
            inputs = {up: resolve(up).key for up in stage.upstream(cfg)}
            settings, code, libraries = stage.settings(cfg), code_version(name), library_versions()
            key = output_key(name, spec.format_version, {"settings": settings, "code": code, "libraries": libraries},
                             inputs)
            description: dict[str, Any] = {"format_version": spec.format_version, "code": code,
                                           "libraries": libraries, "settings": settings, "inputs": inputs}
            if not spec.recording_apart:  # the recording in the folder was made with these
                description["rerun"] = asdict(cfg.rerun)
            home = ctx.dataset_dir if spec.writes_raw else None
            outputs[name] = StageOutput(ctx.processed_dir, name, key, description, home=home)
        return outputs[name]

    for name in (RAW_STAGE.name, *names):  # the raw dataset: every selection and alias is checked against it
        resolve(name)
    return outputs


def with_outputs(ctx: RunContext, outputs: dict[str, StageOutput]) -> RunContext:
    """``ctx`` with each stage's output folder (:meth:`RunContext.stage_dir`); the raw dataset's is
    :attr:`RunContext.raw_dir`."""
    return replace(ctx, outputs={name: out.folder for name, out in outputs.items()})


def _alias(cfg: Config, ctx: RunContext, spec: StageSpec) -> str:
    """The readable alias of a stage's output: its selection's tag (``all``, ``class-transitive``, ...); the raw
    dataset's ``latest``."""
    if spec.writes_raw:
        return LATEST
    return dataset_selection(cfg.dataset, ctx.raw_dir, analysis=spec.analysis).tag


def _link_run_file(source: str, destination: str) -> None:
    """One run file into the run's folder: a recording with the run's recording id (:func:`rrlog.link_recording`),
    any other linked."""
    (rrlog.link_recording if source.endswith(".rrd") else link_or_copy)(source, destination)


def _move_unkeyed_dataset(ctx: RunContext) -> None:
    """A raw dataset of the layout before keyed folders (its files directly in ``data/raw/<name>/``) is moved aside.

    To ``data/raw/<name>.unkeyed/`` (:func:`pipeline.core.runs.store.move_aside`), never deleted, so the
    keyed datasets get a folder of their own; one warning names both. Under the dataset name's lock,
    so two runs do not both move it.
    """
    home = ctx.dataset_dir
    if not holds_unkeyed_dataset(home):
        return
    with exclusive_lock(dataset_lock(home)):
        if holds_unkeyed_dataset(home):  # not moved meanwhile by another run
            aside = move_aside(home)
            log.warning("%s held a raw dataset of the layout before keyed folders; moved it to %s (the datasets of "
                        "this name are now in %s/<key>/, the newest at %s/%s)", home, aside, home, home, LATEST)


def _copy_run_files(folder: Path, run_dir: Path) -> None:
    """A stage output's run files (recordings, figures, summaries) into the run's folder.

    Hard-linked (:func:`pipeline.core.io.files.link_or_copy`): outputs in the keyed folders are
    never changed in place, and evaluate's trajectories alone are over 100 MB; an edited
    shared file makes the cached output fail its manifest check, and it is recomputed.
    A recording made by a run of other settings is linked as a copy stamped with this
    run's recording id (:func:`pipeline.core.runs.rrlog.link_recording`; the stamped copies
    are kept beside it, in ``.stamped/``, and not copied themselves). A run with
    ``rerun.enabled=false`` links them as they are (:func:`pipeline.core.runs.rrlog.set_run` is not called
    with an id), so it writes nothing into the cached folders.
    """
    if (folder / RUN_FILES).is_dir():
        shutil.copytree(folder / RUN_FILES, run_dir, dirs_exist_ok=True, copy_function=_link_run_file,
                        ignore=shutil.ignore_patterns(rrlog.STAMPED_DIR))


@contextmanager
def _full_disk_named(folder: Path) -> Iterator[None]:
    """A full file system met by any write in the block, as one :class:`DiskFullError` line naming the file.

    The keyed outputs' own files are written through :func:`pipeline.core.io.files.atomic_path`,
    which says so itself; other writes (a stage's figures and reports, the run files copied
    into the run folder) raise whatever their library raises. The file is the one the error
    names (the destination of a copy), else ``folder``, where the block writes.
    """
    try:
        yield
    except PipelineError:
        raise
    except Exception as exc:
        if not is_disk_full(exc):
            raise
        seen: BaseException | None = exc
        path: str | Path = folder
        while seen is not None:
            named = getattr(seen, "filename2", None) or getattr(seen, "filename", None)
            if isinstance(seen, shutil.Error) and seen.args and isinstance(seen.args[0], list):
                # copytree's errors, collected: (source, destination, why) of each file it could not copy.
                named = next((dst for _, dst, why in seen.args[0] if is_disk_full(OSError(why))), None)
            if isinstance(named, str | Path) and str(named):
                path = named
                break
            seen = seen.__cause__ or seen.__context__
        raise disk_full_error(path) from None


def _forced(cfg: Config, name: str) -> bool:
    return not cfg.cache.enabled or name in cfg.cache.force or "all" in cfg.cache.force


def _recorded_otherwise(out: StageOutput) -> dict[str, Any] | None:
    """The rerun settings a complete output's recording was made with, if a run asking for recordings needs others.

    None when the output serves this run as it is: this run logs nothing
    (``rerun.enabled=false``), or the output was recorded with the same
    ``rerun.*``. Then it is recomputed into the same key: the same data, with
    the recording this run asks for.
    """
    wanted = out.description.get("rerun")
    if wanted is None or not wanted.get("enabled", False):
        return None
    made = out.read_description().get("rerun")
    return None if made == wanted else (made or {})


def _verify_upstream(spec: StageSpec, stage: Stage, cfg: Config, outputs: dict[str, StageOutput],
                     whole: set[str]) -> dict[str, str]:
    """Check the outputs the stage reads before it computes; returns each one's fingerprint, by stage.

    Each upstream output is verified once per run (:meth:`StageOutput.problems`, its files' bytes
    against their checksums); one computed or verified earlier in the run (in ``whole``) is not
    read again. The fingerprints are what a per-subject checkpoint was made from
    (:func:`_prepare_partial`).

    Raises
    ------
    DataError
        Naming the damaged file, the checksum expected and the one found, and the stage to rerun.
    """
    fingerprints = {}
    for up in stage.upstream(cfg):
        out = outputs[up]
        if up not in whole:
            problems = out.problems()
            if problems:
                raise DataError(
                    f"stage {spec.name!r} reads the {up} output {out.folder}, which is damaged: "
                    f"{'; '.join(problems[:3])}; rerun `python -m pipeline +stage={up}` to recompute it"
                )
            whole.add(up)
        fingerprints[up] = out.fingerprint()
    return fingerprints


def _prepare_partial(resume: Path, inputs: dict[str, str], forced: bool) -> None:
    """Keep the per-subject checkpoints in ``resume`` only if they were made from these inputs' bytes.

    ``resume/inputs.json`` records the fingerprints of the outputs the
    checkpoints were computed from: a checkpoint made from an upstream output
    that has since been regenerated with other bytes, or one a forced run
    would reuse, is discarded (the log says so), so the stage recomputes
    every subject.
    """
    record = resume / PARTIAL_INPUTS
    if resume.exists():
        try:
            made_from = read_json(record).get("inputs") if record.exists() else None
        except DataError:
            made_from = None
        if forced or made_from != inputs:
            why = ("the run is forced" if forced else
                   "they were made from other upstream data" if made_from is not None else "their inputs are unknown")
            log.info("discarded the per-subject results in %s: %s", resume, why)
            shutil.rmtree(resume, ignore_errors=True)
    resume.mkdir(parents=True, exist_ok=True)
    if not record.exists():
        write_json({"inputs": inputs}, record)


def _run_keyed(spec: StageSpec, stage: Stage, cfg: Config, ctx: RunContext, out: StageOutput,
               outputs: dict[str, StageOutput], whole: set[str]) -> str:
    """Reuse the stage's output for its key, or compute it into the keyed folder; returns what happened.

    A cached output is reused only if it is whole (:meth:`StageOutput.problems`); a damaged one
    is reported (each damaged file, the checksum expected and the one found) and recomputed. A
    recomputed output replaces whatever is in the keyed folder (:meth:`StageOutput.writing`).
    ``whole`` holds the stages whose outputs this run computed or verified; the stage is added.
    """
    forced = _forced(cfg, spec.name)
    replace_old = out.folder.exists()  # a forced run, a damaged output, an incomplete folder: this run's wins
    if out.is_complete() and forced:
        log.info("stage %s: recomputing key %s (cache.force / cache.enabled=false); it replaces %s",
                 spec.name, out.key, out.folder)
    elif out.is_complete():
        problems = out.problems()
        if problems:
            log.warning("stage %s: the cached output %s is damaged, recomputing it: %s",
                        spec.name, out.folder, "; ".join(problems[:5]))
        else:
            recorded = _recorded_otherwise(out)
            if recorded is None:
                log.info("stage %s: cached, key %s (%s); not recomputed", spec.name, out.key, out.folder)
                whole.add(spec.name)
                return "cached"
            log.info("stage %s: the output of key %s was recorded with other rerun settings (%s); recomputing it for "
                     "this run's recording (the same data)", spec.name, out.key, recorded or "none recorded")
    inputs = _verify_upstream(spec, stage, cfg, outputs, whole)
    start = time.perf_counter()
    resume = out.folder.parent / f"{PARTIAL_PREFIX}{out.key}"  # made by a stage that keeps results there
    _prepare_partial(resume, inputs, forced)
    try:
        with out.writing(replace=replace_old) as tmp:
            try:
                stage.run(cfg, ctx.writing_to(tmp, resume))
            except PipelineError:
                # What the stage rejected explains the failure: keep it in the run's folder, with the run files
                # the stage wrote before it failed (e.g. plan's results of the scenarios it could not plan).
                for table in tmp.glob(rejected_file(spec.name)):
                    ctx.run_dir.mkdir(parents=True, exist_ok=True)
                    shutil.copy(table, ctx.run_dir / table.name)
                if (tmp / RUN_FILES).is_dir():
                    shutil.copytree(tmp / RUN_FILES, ctx.run_dir, dirs_exist_ok=True)
                raise
    finally:
        log.info("stage %s done in %.1f s", spec.name, time.perf_counter() - start)
        if resume.exists() and not any(p.name != PARTIAL_INPUTS for p in resume.iterdir()):
            shutil.rmtree(resume, ignore_errors=True)  # no subject's result kept: nothing to resume
    shutil.rmtree(resume, ignore_errors=True)  # the output is whole: nothing left to resume
    whole.add(spec.name)
    log.info("stage %s: output key %s in %s", spec.name, out.key, out.folder)
    return "computed"


def _check_inputs(stages: list[tuple[StageSpec, Stage]], cfg: Config, ctx: RunContext,
                  outputs: dict[str, StageOutput]) -> None:
    """Every selected stage's inputs, before any stage starts work: each must be there, or made earlier in this run.

    An input that a stage of this run writes before it counts as present; any
    other must exist now (a keyed output of the same settings, or the files
    the stage's ``inputs`` names). Raises :class:`MissingInputError` naming
    the stage to run first: the one whose output is missing, or whose output
    folder a missing file belongs in (:func:`writers_of`).
    """
    in_this_run: set[str] = set()
    for spec, stage in stages:
        ups = stage.upstream(cfg)
        # The raw dataset is checked by its files (the stage's inputs), which the message then names.
        absent = [up for up in ups if up not in in_this_run and not _SPECS[up].writes_raw
                  and not outputs[up].is_complete()]
        if absent:
            raise MissingInputError(
                f"stage {spec.name!r} needs the {absent[0]} output for these settings "
                f"({outputs[absent[0]].folder} is missing); run `python -m pipeline +stage={absent[0]}` "
                "with the same settings first (or +stage=all)"
            )
        if not any(up in in_this_run for up in ups):
            missing = [p for p in stage.inputs(cfg, ctx) if not p.exists()]
            if missing:
                needed = ", ".join(str(p) for p in missing)
                writers = writers_of(missing, ups, outputs)
                if not writers:  # e.g. a file named by hand in the config
                    raise MissingInputError(f"stage {spec.name!r} needs {needed}, which is no stage's output: "
                                            "check the path in the config")
                first = writers[0] if len(writers) == 1 else f"[{','.join(writers)}]"
                raise MissingInputError(
                    f"stage {spec.name!r} needs {needed}; run `python -m pipeline +stage={first}` first (or +stage=all)"
                )
        in_this_run.add(spec.name)


def run(cfg: DictConfig | Config, ctx: RunContext, on_start: Callable[[str], None] | None = None) -> RunContext:
    """Validate every selected stage, then run (or reuse) them in order.

    ``cfg`` is the composed config (or its typed objects); the stages get the
    typed objects of :func:`pipeline.config.resolve_config`, whose range
    checks run here, before any stage starts. ``on_start(name)`` is called as
    each stage starts work (an error before the first call is a failed start).

    Returns
    -------
    RunContext
        ``ctx`` with every stage's output folder filled in (:meth:`RunContext.stage_dir`).
    """
    typed = resolve_config(cfg)
    if typed.stage is None:
        raise ConfigError(
            "no stage chosen: add +stage=<name> with <name> one of all, " + ", ".join(STAGE_NAMES)
        )
    unknown = [s for s in typed.cache.force if s != "all" and s not in STAGE_NAMES]
    if unknown:
        raise ConfigError(f"cache.force names unknown stage(s) {unknown}; choose from all, {', '.join(STAGE_NAMES)}")
    specs = stages_to_run(typed.stage.name)
    stages = [(spec, spec.load()) for spec in specs]
    for _, stage in stages:
        stage.validate(typed)
    outputs = stage_outputs(typed, ctx, [spec.name for spec in specs])
    ctx = with_outputs(ctx, outputs)
    _clean_stale_temporaries(ctx)
    # Every stage's .rrd of this run: one recording id, named by what the run shows (cached files of the same
    # settings carry it). A run that records nothing (rerun.enabled=false) has no recording to merge the cached
    # files into: they are linked as they are, never stamped into the cached output folders.
    rrlog.set_run(rrlog.run_recording_id({spec.name: outputs[spec.name].key for spec in specs}, asdict(typed.rerun))
                  if typed.rerun.enabled else None)
    _check_inputs(stages, typed, ctx, outputs)
    record: dict[str, dict[str, str]] = {}
    whole: set[str] = set()  # stages whose outputs this run computed or verified (each is verified once per run)
    for spec, stage in stages:
        log.info("stage %s: %s", spec.name, spec.summary)
        out = outputs[spec.name]
        if on_start is not None:
            on_start(spec.name)
        if spec.writes_raw:
            _move_unkeyed_dataset(ctx)
        with _full_disk_named(out.folder.parent):
            status = _run_keyed(spec, stage, typed, ctx, out, outputs, whole)
        with _full_disk_named(ctx.run_dir):
            stage.finish(typed, ctx)
            _copy_run_files(out.folder, ctx.run_dir)
            alias = point_alias(out, _alias(typed, ctx, spec))
            record[spec.name] = {"key": out.key, "folder": str(out.folder), "alias": str(alias), "status": status}
            write_json(record, ctx.run_dir / "outputs.json")
    return ctx
