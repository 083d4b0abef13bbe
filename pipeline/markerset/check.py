"""The dry run of a recorded-data import: what a folder's files are under a marker-set file, and whether it imports.

:func:`dry_run` goes through the import's own steps without writing
anything: the files of the folder classified by the marker set's
``files`` patterns (:meth:`~pipeline.core.markers.markerset.MarkerSet.parse_name`),
the selection (:func:`~pipeline.stages.synth.importer.check_selection`), the
labels (:func:`~pipeline.stages.synth.importer.check_labels`) and each
subject's still posture against ``lab.up``
(:func:`~pipeline.stages.synth.importer.still_posture`,
:func:`~pipeline.stages.synth.importer.check_still`,
:func:`~pipeline.stages.synth.importer.check_lab_axes`), in the order the
synth stage runs them. Where a step stops the import its message is kept as
the verdict, and the dry run goes on reporting what it can: the files ignored
and why, every role's markers found or missing in every file, each marker's
visible share (the fraction of frames with a sample) in every file, and the
lab-axis check of every subject.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config.dataset import PostureConfig
from pipeline.core.markers.lab_axes import nearest_axis, tilt_deg, to_project_frame
from pipeline.core.markers.markerset import (
    ISB_THORAX_KEYS,
    LANDMARK_ROLES,
    RECORDING_SUFFIXES,
    MarkerSet,
    TrialFile,
    TrunkKind,
)
from pipeline.core.markers.models import SUPPORTS
from pipeline.core.vocabulary.errors import PipelineError
from pipeline.stages.synth import importer
from pipeline.stages.synth.formats import read_labels, read_recording


@dataclass(frozen=True)
class FileEntry:
    """One file under the folder and what the marker set makes of it.

    Attributes
    ----------
    file : str
        Its path under the folder (POSIX).
    kind : str
        ``trial``, ``static`` or ``ignored``.
    trial : TrialFile or None
        Subject, paper task and rep (a static trial: task = rep = 0).
    reason : str
        Why an ignored file is ignored: ``files.ignore``, ``files.keep``, ``no pattern matched``,
        ``not a recording`` or ``unusable name`` (the last two kinds stop the import).
    rule : str
        The pattern, filter or value behind the reason.
    """

    file: str
    kind: str
    trial: TrialFile | None = None
    reason: str = ""
    rule: str = ""

    @property
    def stops_import(self) -> bool:
        """Whether the import refuses the folder because of this file."""
        return self.reason in ("no pattern matched", "unusable name")


def roles(mset: MarkerSet) -> list[tuple[str, tuple[str, ...]]]:
    """Every role of the marker set as (its key in the file, its labels), trunk, segments, extras, landmarks."""
    t = mset.trunk
    out: list[tuple[str, tuple[str, ...]]]
    if t.kind == TrunkKind.plate:
        out = [("trunk.markers", t.markers)]
    elif t.kind == TrunkKind.sternum_acromions:
        out = [("trunk.sternum", (str(t.sternum),)), ("trunk.left_acromion", t.left_acromion),
               ("trunk.right_acromion", t.right_acromion)]
    else:
        out = [(f"trunk.{k}", (n,)) for k, n in zip(ISB_THORAX_KEYS, t.thorax, strict=True)]
        if t.acromion:
            out.append(("trunk.acromion", t.acromion))
    out += [(f"segments.{s}", mset.segments[s].markers) for s in SUPPORTS]
    if mset.extra_markers:
        out.append(("extra_markers", mset.extra_markers))
    out += [(f"landmarks.{r}", (mset.landmarks[r],)) for r in LANDMARK_ROLES if r in mset.landmarks]
    return out


def classify(folder: Path, mset: MarkerSet) -> list[FileEntry]:
    """Every file under ``folder`` (recursively, sorted), matched or ignored with its reason."""
    entries = []
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if path.suffix.lower() not in RECORDING_SUFFIXES:
            entries.append(FileEntry(rel, "ignored", reason="not a recording",
                                     rule=f"suffix {path.suffix or '(none)'!r}: the readers take "
                                          f"{', '.join(RECORDING_SUFFIXES)}"))
            continue
        parsed = mset.parse_name(path.name)
        if isinstance(parsed, TrialFile):
            entries.append(FileEntry(rel, "static" if parsed.task == 0 else "trial", parsed))
        elif parsed is None:
            static = f", files.static {mset.files.static.pattern!r}" if mset.files.static is not None else ""
            entries.append(FileEntry(rel, "ignored", reason="no pattern matched",
                                     rule=f"files.trial {mset.files.trial.pattern!r}{static}"))
        elif parsed == "skipped":
            reason, rule = _why_skipped(path.name, mset)
            entries.append(FileEntry(rel, "ignored", reason=reason, rule=rule))
        else:
            entries.append(FileEntry(rel, "ignored", reason="unusable name", rule=parsed))
    return entries


def _why_skipped(name: str, mset: MarkerSet) -> tuple[str, str]:
    """Which ``files.keep`` filter or ``files.ignore`` pattern made :meth:`MarkerSet.parse_name` skip ``name``."""
    m = mset.files.trial.match(name)
    if m:
        for group, wanted in mset.files.keep.items():
            if m[group] != wanted:
                return "files.keep", f"files.keep.{group}: {wanted!r} (this file: {m[group]!r})"
    for i, pattern in enumerate(mset.files.ignore):
        if pattern.search(name):
            return "files.ignore", f"files.ignore[{i}] {pattern.pattern!r}"
    raise AssertionError(f"{name}: parse_name skipped it but no keep filter or ignore pattern applies")


@dataclass
class DryRun:
    """What :func:`dry_run` found; :meth:`to_dict` is the ``--json`` document."""

    folder: Path
    mset: MarkerSet
    files: list[FileEntry]
    subjects: list[int]
    tasks: list[int]
    reps: int
    defaults: list[str]
    named: list[tuple[int, int, int]] = field(default_factory=list)
    selection: importer.RecordedSelection | None = None
    labels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    read_errors: dict[str, str] = field(default_factory=dict)
    visible: dict[str, dict[str, float]] = field(default_factory=dict)
    lab: dict[int, dict[str, Any]] = field(default_factory=dict)
    error: str | None = None  # the message the import would stop with

    @property
    def ok(self) -> bool:
        return self.error is None

    def needed(self, entry: FileEntry) -> set[str]:
        """The labels the import needs in this file (a static trial's, or a movement trial's)."""
        return set(self.mset.static_markers if entry.kind == "static" else importer.trial_labels(self.mset))

    def role_rows(self, entry: FileEntry) -> list[dict[str, Any]]:
        """Each role's labels in one file: found, missing, and whether the import needs them there."""
        have = set(self.labels.get(entry.file, ()))
        needed = self.needed(entry)
        return [{"role": key, "labels": list(names), "found": [n for n in names if n in have],
                 "missing": [n for n in names if n not in have], "needed": all(n in needed for n in names)}
                for key, names in roles(self.mset)]

    def to_dict(self) -> dict[str, Any]:
        def trial(entry: FileEntry) -> dict[str, Any]:
            assert entry.trial is not None
            row: dict[str, Any] = {"file": entry.file, "kind": entry.kind, "subject": entry.trial.subject}
            if entry.kind == "trial":
                row |= {"task": entry.trial.task, "task_label": self.mset.task_label(entry.trial.task),
                        "rep": entry.trial.rep}
            return row | {"roles": self.role_rows(entry), "visible": self.visible.get(entry.file, {}),
                          **({"read_error": self.read_errors[entry.file]} if entry.file in self.read_errors else {})}

        selection = None
        if self.selection is not None:
            selection = {
                "trials": [{"subject": k.subject, "task": k.task, "rep": k.rep,
                            "file": p.relative_to(self.folder).as_posix()} for k, p in self.selection.trials.items()],
                "statics": {str(s): p.relative_to(self.folder).as_posix() for s, p in self.selection.statics.items()},
                "missing": [list(k) for k in self.selection.missing],
            }
        return {
            "folder": str(self.folder), "markerset": self.mset.source, "ok": self.ok, "error": self.error,
            "matched": [trial(e) for e in self.files if e.kind != "ignored"],
            "ignored": [{"file": e.file, "reason": e.reason, "rule": e.rule}
                        for e in self.files if e.kind == "ignored"],
            "lab_axes": {"up": self.mset.lab.up, "forward": self.mset.lab.forward,
                         "subjects": {str(s): v for s, v in self.lab.items()}},
            "selection": {"subjects": self.subjects, "tasks": self.tasks, "reps": self.reps,
                          "trials": [list(k) for k in self.named], "defaults": self.defaults, "files": selection},
        }


def dry_run(folder: Path, mset: MarkerSet, subjects: list[int] | None = None, tasks: list[int] | None = None,
            reps: int | None = None, posture: PostureConfig | None = None,
            named: list[tuple[int, int, int]] | None = None) -> DryRun:
    """Everything the import of ``folder`` with ``mset`` would do, reported, nothing written (module docstring).

    Parameters
    ----------
    subjects, tasks, reps
        The selection's filters (``dataset.subjects``, ``dataset.tasks`` as task ids, ``dataset.reps``); each
        one not given is every subject, every task and the highest rep among the matched trials.
    posture : PostureConfig, optional
        ``dataset.posture`` (default: the config's defaults).
    named : list of (subject, task, rep), optional
        ``dataset.trials``: exactly these trials (within the filters).
    """
    posture = posture or PostureConfig()
    entries = classify(folder, mset) if folder.is_dir() else []
    found = [e.trial for e in entries if e.kind == "trial" and e.trial is not None]
    defaults: list[str] = []
    if subjects is None:
        subjects, defaults = sorted({t.subject for t in found}), [*defaults, "subjects"]
    if tasks is None:
        tasks, defaults = sorted({t.task for t in found}), [*defaults, "tasks"]
    if reps is None:
        reps, defaults = max((t.rep for t in found), default=1), [*defaults, "reps"]
    run = DryRun(folder, mset, entries, subjects, tasks, reps, defaults, named=list(named or []))
    errors: list[str] = []
    try:
        run.selection = importer.check_selection(folder, mset, subjects, tasks, reps, named)
    except PipelineError as exc:
        errors.append(str(exc))
    # The files the import would read: the selection's, or, where it fails, the matched files within the filters.
    if run.selection is not None:
        taken = {*run.selection.trials.values(), *run.selection.statics.values()}
        chosen = [e for e in entries if folder / e.file in taken]
    else:
        chosen = [e for e in entries if e.trial is not None and e.trial.subject in subjects
                  and (e.kind == "static" or (e.trial.task in tasks and e.trial.rep <= reps))]
    for e in entries:
        if e.trial is not None:
            try:
                run.labels[e.file] = read_labels(folder / e.file)
            except PipelineError as exc:
                run.read_errors[e.file] = str(exc)
    if run.selection is not None:
        try:
            importer.check_labels(run.selection, mset)
        except PipelineError as exc:
            errors.append(str(exc))
    errors += _read_and_check_axes(run, chosen, posture)
    run.error = errors[0] if errors else None
    return run


def _mean(markers_mm: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Each marker's mean position (3,) over frames (n, len(names), 3), gaps left out (NaN if never seen)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # mean of an empty slice: a marker never seen
        return {n: np.nanmean(markers_mm[:, i], axis=0) for i, n in enumerate(names)}


def _read_and_check_axes(run: DryRun, chosen: list[FileEntry], posture: PostureConfig) -> list[str]:
    """Read every matched file once (visible shares) and check each chosen subject's posture as the import does.

    Returns the messages the import would stop with, in its order: a file it cannot read, the static
    trials' subjects, then the subjects whose posture is a window of their trials, then mixed frame rates.
    """
    mset, folder = run.mset, run.folder
    rotation = mset.lab.rotation
    trunk = mset.trunk_markers
    window_names = importer.window_labels(mset)
    kept = mset.static_markers if importer.posture_from_trials(mset) else trunk
    chosen_files = {e.file for e in chosen}
    statics = {e.trial.subject for e in chosen if e.kind == "static" and e.trial is not None}
    windows: dict[int, importer.StillPosture | None] = {}
    trunk_means: dict[int, tuple[Path, dict[str, np.ndarray]]] = {}
    static_errors: list[str] = []
    errors: list[str] = []
    rates: set[float] = set()
    for entry in run.files:
        if entry.trial is None or entry.file in run.read_errors:
            continue
        path = folder / entry.file
        try:
            rec = read_recording(path)
        except PipelineError as exc:
            run.read_errors[entry.file] = str(exc)
            if entry.file in chosen_files:
                errors.append(str(exc))
            continue
        visible = np.isfinite(rec.markers_mm).all(axis=-1).mean(axis=0)  # (n_markers,)
        index = {n: i for i, n in enumerate(rec.marker_names)}
        run.visible[entry.file] = {n: float(visible[index[n]]) for n in mset.static_markers if n in index}
        if entry.file not in chosen_files:
            continue
        s = entry.trial.subject
        if not set(window_names) <= set(index) or not set(trunk) <= set(index):
            continue  # the labels' check reports it
        trial = dataclasses.replace(rec, markers_mm=to_project_frame(rec.markers_mm, rotation))
        if entry.kind == "static":
            static_errors += _axes(run, s, path, "static trial", _mean(trial.select(trunk), trunk), posture)
            continue
        rates.add(rec.rate_hz)
        if s in statics or not set(kept) <= set(index):
            continue
        windows[s] = importer.still_posture(windows.get(s), path, rec.rate_hz, trial.select(window_names),
                                            trial.select(kept), kept, posture)
        if not importer.posture_from_trials(mset) and s not in trunk_means:
            trunk_means[s] = (path, _mean(trial.select(trunk), trunk))
    window_errors: list[str] = []
    for s, best in sorted(windows.items()):
        if best is None and s in trunk_means:
            window_errors += _axes(run, s, trunk_means[s][0], "trunk markers' mean over the trial",
                                   trunk_means[s][1], posture)
            continue
        try:
            still = importer.check_still(s, best, mset, posture)
        except PipelineError as exc:
            run.lab[s] = {"posture": "no still window", "ok": False, "error": str(exc)}
            window_errors.append(str(exc))
            continue
        w = still.window
        where = (f"stillest window, frames {w.first_frame}-{w.first_frame + w.n_frames - 1} "
                 f"({w.max_speed_mm_s:.1f} mm/s)")
        window_errors += _axes(run, s, still.path, where, _mean(still.markers_mm, kept), posture)
    if len(rates) > 1:
        errors.append(f"{folder}: trials have different frame rates {sorted(rates)}")
    return errors[:1] + static_errors + window_errors + errors[1:]


def _axes(run: DryRun, subject: int, path: Path, posture_kind: str, posture_mm: dict[str, np.ndarray],
          posture: PostureConfig) -> list[str]:
    """One subject's lab-axis check (:func:`~pipeline.stages.synth.importer.check_lab_axes`) into ``run.lab``."""
    mset = run.mset
    row: dict[str, Any] = {"file": path.relative_to(run.folder).as_posix(), "posture": posture_kind,
                           "tolerance_deg": posture.max_tilt_deg}
    axis = mset.trunk_long_axis(posture_mm)
    if np.all(np.isfinite(axis)):
        row["trunk_axis"] = nearest_axis(mset.lab.rotation.T @ axis)  # in the lab's own axes
        row["tilt_deg"] = tilt_deg(axis, "+z")  # the check's own measure, kept where it fails
    try:
        row["tilt_deg"] = importer.check_lab_axes(subject, path, posture_mm, mset, posture)
    except PipelineError as exc:
        run.lab[subject] = row | {"ok": False, "error": str(exc)}
        return [str(exc)]
    run.lab[subject] = row | {"ok": True}
    return []


# --- the report -----------------------------------------------------------------------------------------------


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(r) + " |" for r in rows)]


def _percent(share: float | None) -> str:
    if share is None:
        return "absent"
    return "100" if share == 1.0 else f"{100 * share:.1f}"


def report(run: DryRun) -> str:
    """The dry run as Markdown: files, roles, visible shares, lab axes, selection and the verdict."""
    mset = run.mset
    matched = [e for e in run.files if e.kind != "ignored"]
    ignored = [e for e in run.files if e.kind == "ignored"]
    out = [f"# Dry run: {run.folder} with {mset.source}", ""]
    out += [f"## Files matched ({len(matched)})", ""]
    rows = []
    for e in matched:
        assert e.trial is not None
        if e.kind == "static":
            rows.append([e.file, str(e.trial.subject), "static", "", "read error" if e.file in run.read_errors else ""])
        else:
            rows.append([e.file, str(e.trial.subject), f"{e.trial.task} ({mset.task_label(e.trial.task)})",
                         str(e.trial.rep), "read error" if e.file in run.read_errors else ""])
    out += _table(["file", "subject", "task", "rep", "note"], rows) if rows else ["(none)"]
    out += ["", f"## Files ignored ({len(ignored)})", ""]
    out += (_table(["file", "reason", "rule"], [[e.file, e.reason + (" (stops the import)" if e.stops_import else ""),
                                                 e.rule] for e in ignored]) if ignored else ["(none)"])
    out += ["", "## Roles per file", "", "Each role's labels in the marker-set file:", ""]
    out += _table(["role", "labels"], [[k, ", ".join(v)] for k, v in roles(mset)])
    out += ["", "ok: every label found; missing: labels the file lacks (the import needs them); "
                "(missing): labels the file lacks that the import does not need in it.", ""]
    role_keys = [k for k, _ in roles(mset)]
    rows = []
    for e in matched:
        if e.file in run.read_errors:
            rows.append([e.file, *["?"] * len(role_keys)])
            continue
        cells = []
        for r in run.role_rows(e):
            if not r["missing"]:
                cells.append("ok")
            else:
                text = "missing " + ", ".join(r["missing"])
                cells.append(text if r["needed"] else f"({text})")
        rows.append([e.file, *cells])
    out += _table(["file", *role_keys], rows) if rows else ["(no matched file)"]
    names = list(mset.static_markers)
    out += ["", "## Visible share (% of frames with a sample)", ""]
    rows = [[e.file, *(_percent(run.visible[e.file].get(n)) for n in names)] for e in matched if e.file in run.visible]
    out += _table(["file", *names], rows) if rows else ["(no file read)"]
    lab = mset.lab
    out += ["", f"## Lab axes (lab.up: {lab.up!r}{f', lab.forward: {lab.forward!r}' if lab.forward else ''})", ""]
    rows = []
    for s, r in sorted(run.lab.items()):
        tilt = f"{r['tilt_deg']:.1f}" if "tilt_deg" in r else ""
        verdict = "ok" if r["ok"] else "FAILS: " + r["error"]
        rows.append([str(s), f"{r.get('file', '')} ({r['posture']})", r.get("trunk_axis", "?"), tilt, verdict])
    out += (_table(["subject", "posture", "trunk points along", "tilt from lab.up (deg)", "verdict"], rows)
            if rows else ["(no subject checked)"])
    out += ["", "## Selection", ""]
    given = [k for k in ("subjects", "tasks", "reps") if k not in run.defaults]
    if run.named:
        out += ["trials named: " + ", ".join(str(tuple(k)) for k in run.named), ""]
    out += [f"subjects {run.subjects}, tasks {run.tasks}, reps {run.reps}"
            + (f" (from the matched files: {', '.join(run.defaults)}" + (f"; given: {', '.join(given)})" if given
                                                                        else ")") if run.defaults else ""), ""]
    if run.selection is not None:
        by_trial: dict[tuple[int, int], list[int]] = defaultdict(list)
        for k in run.selection.trials:
            by_trial[(k.subject, k.task)].append(k.rep)
        statics = run.selection.statics
        out += _table(["subject", "task", "reps", "static trial"],
                      [[str(s), f"{t} ({mset.task_label(t)})", ", ".join(map(str, r)),
                        statics[s].relative_to(run.folder).as_posix() if s in statics else "-"]
                       for (s, t), r in by_trial.items()])
        out += ["", f"{len(run.selection.trials)} trial(s), {len(statics)} static trial(s)."]
        missing = run.selection.missing
        if missing:
            out += [f"Not recorded, so not imported ({len(missing)} of subjects x tasks x reps): "
                    + ", ".join(str(tuple(k)) for k in missing) + "."]
    else:
        out += ["(no selection: see the verdict)"]
    out += ["", "## Verdict", ""]
    if run.ok:
        out += ["The import would run."]
    else:
        out += [f"The import would stop: {run.error}"]
    return "\n".join(out) + "\n"

