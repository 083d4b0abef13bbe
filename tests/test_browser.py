"""What a person sees in a real browser: the MLflow UI on a tracked run and the Rerun web viewer on its recordings.

A tiny ``+stage=all`` run (and a second, ``+stage=fpca fpca.n_components=3``) is tracked in a
SQLite store in a temporary folder. Playwright drives Debian's headless Chromium
(``apt-get install chromium``; Playwright's own browser download is not used) against

* the MLflow UI on that store (the project's ``python -m pipeline.runs ui`` where it exists,
  else ``mlflow ui``): it must open on the runs table, not on the GenAI page ("Send your first
  trace"); the runs table shows the run names, which say what ran; an artifact opens in the
  artifact view (a figure as an image, ``report.md`` rendered); the recordings are artifacts;
* the Rerun web viewer (``python -m rerun --web-viewer --serve-web <file>``) on one recording of
  each stage: the viewer has not panicked and shows no error overlay, its active recording is
  the file's, the blueprint it holds names the stage's panels, and its canvas is not blank.

The viewer draws everything, panel titles included, into one WebGL canvas: its DOM holds no
text and no accessibility nodes (egui's AccessKit tree is not built on the web). What can be
asserted comes from the viewer itself through the page's ``window._handle`` (its ``WebHandle``):
``has_panicked()``, ``viewer_state()`` (the active recording's URI) and ``save_blueprint()``
(the active blueprint, read back with :func:`pipeline.core.runs.rrlog.stored_components`), plus
the screenshot's pixels. Screenshots of every page go to the test's temporary folder.

Run with ``pytest -m slow tests/test_browser.py``; skipped when Playwright or Chromium is missing.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import pytest

from pipeline.core.runs.rrlog import recording_stamp, stored_components
from testkit import browser
from testkit.pipeline_helpers import REPO

needs_browser = pytest.mark.skipif(bool(browser.missing()), reason="needs " + "; ".join(browser.missing()))

EXPERIMENT = "browser-test"
#: A small dataset and plan: 12 trials, one task, one placement and variant, one sampled trial per recording.
SMALL = ["dataset.name=browser", "dataset.subjects=2", "dataset.tasks=[1,6,12]", "dataset.reps=2",
         "plan.task=T1", "plan.placement=on_free_path", "plan.variant=exact", "evaluate.folds=2",
         "evaluate.min_group_trials=2", "evaluate.n_components=3", "evaluate.figure_trials=1",
         "rerun.sample_size=1", "compute.n_jobs=1", "compute.progress=false", f"tracking.experiment={EXPERIMENT}"]
#: The second run: fpca again with another component count (upstream stages cached).
SECOND = ["+stage=fpca", "fpca.n_components=3"]
#: What the GenAI landing page of an MLflow 3 experiment says.
GENAI_LANDING = "Send your first trace"
TIMEOUT_MS = 120_000  # software rendering on a shared 2-core machine is slow

#: One recording per stage (the plan scenario with one obstacle) and the panel titles its blueprint must name.
RECORDINGS: dict[str, tuple[str, list[str]]] = {
    "synth": ("synth.rrd", ["markers and skeleton (mm)", "true joint angles (rad)"]),
    "calibrate": ("calibrate.rrd", ["markers and skeleton (mm)", "joint angles (rad)", "marker residual RMS (mm)"]),
    "identify": ("identify.rrd", ["markers and skeleton (mm)", "joint angles (rad)", "innovation RMS (mm)"]),
    "normalize": ("normalize.rrd", [r"s\d\d/t\d\d/r\d raw \(rad\)", r"s\d\d/t\d\d/r\d normalised \(rad\)"]),
    "fpca": ("fpca.rrd", [*(rf"DoF {j} contribution \(rad\)" for j in range(1, 8)), "mean explained variance"]),
    "plan": ("plan/rerun/T1_obs1_on_free_path.rrd",
             ["arm and obstacles (mm)", "scenario", "joint angles (exact, rad)", "joint speeds (exact, rad/s)",
              "free-path clearance (mm)"]),
    "evaluate": ("evaluate.rrd", ["human and generated arms (mm)", "methods", *(f"q{j} (rad)" for j in range(1, 8))]),
}


@dataclass(frozen=True)
class Tracked:
    """The tracked runs: the store's URI, the experiment's id, the first run's id and folder, run id -> run name."""

    uri: str
    experiment_id: str
    first_run: str
    run_dir: Path
    names: dict[str, str]


def _pipeline(args: list[str], root: Path, run_dir: Path) -> None:
    cmd = [sys.executable, "-m", "pipeline", *args, f"paths.raw={root / 'raw'}",
           f"paths.processed={root / 'processed'}", f"hydra.run.dir={run_dir}",
           f"tracking.uri=sqlite:///{root / 'mlflow.db'}", *SMALL]
    result = subprocess.run(cmd, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True,
                            text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.fixture(scope="module")
def tracked(tmp_path_factory: pytest.TempPathFactory) -> Tracked:
    from mlflow import MlflowClient

    root = tmp_path_factory.mktemp("browser")
    _pipeline(["+stage=all"], root, root / "run-all")
    _pipeline(SECOND, root, root / "run-fpca")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name(EXPERIMENT)
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id])
    assert len(runs) == 2
    first = min(runs, key=lambda r: r.info.start_time)
    return Tracked(uri, experiment.experiment_id, first.info.run_id, root / "run-all",
                   {r.info.run_id: r.info.run_name for r in runs})


@pytest.fixture(scope="module")
def context() -> Any:
    with browser.chromium() as ctx:
        ctx.set_default_timeout(TIMEOUT_MS)
        yield ctx


@dataclass(frozen=True)
class UI:
    """The MLflow UI: the URL a person is told to open, and the server's root."""

    url: str
    base: str


@pytest.fixture(scope="module")
def mlflow_ui(tracked: Tracked, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The MLflow UI on the store."""
    port = browser.free_port()
    base = f"http://{browser.HOST}:{port}"
    if importlib.util.find_spec("pipeline.runs.ui") is not None:  # the project's launcher
        cmd = [sys.executable, "-m", "pipeline.runs", "ui", "--port", str(port), "--uri", tracked.uri,
               "--experiment", EXPERIMENT]
    else:
        cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", tracked.uri, "--host", browser.HOST,
               "--port", str(port), "--workers", "1"]
    log = tmp_path_factory.mktemp("mlflow-ui") / "server.log"
    with browser.serve(cmd, base + "/", log, timeout_s=300, cwd=REPO) as server:
        printed = re.search(r"MLflow UI on (http://\S+)", server.output())  # where the launcher says to go
        yield UI(printed.group(1) if printed else base + "/", base)


def _open_experiment(page: Any, url: str) -> str:
    """Open ``url`` as a person would and, on MLflow's home page, click the experiment; the page's text."""
    page.goto(url)
    page.wait_for_function(f"document.body.innerText.includes({EXPERIMENT!r})", timeout=TIMEOUT_MS)
    if "/experiments/" not in page.url:
        page.get_by_role("link", name=EXPERIMENT, exact=True).first.click()
    # Either landing: the runs table's header or the GenAI onboarding.
    page.wait_for_function(f"['Run Name', {GENAI_LANDING!r}].some(t => document.body.innerText.includes(t))",
                           timeout=TIMEOUT_MS)
    time.sleep(2)  # the table fills in after its header
    return str(page.inner_text("body"))


@pytest.mark.slow
@needs_browser
def test_mlflow_opens_the_experiment_on_its_runs_table(mlflow_ui: UI, tracked: Tracked, context: Any,
                                                       tmp_path: Path) -> None:
    page = context.new_page()
    try:
        text = _open_experiment(page, mlflow_ui.url)
        page.screenshot(path=tmp_path / "mlflow_experiment.png")
        assert GENAI_LANDING not in text, f"the experiment opens on MLflow's GenAI page ({page.url})"
        for name in tracked.names.values():
            page.get_by_role("link", name=name, exact=True).first.wait_for(timeout=30_000)
    finally:
        page.close()


@pytest.mark.slow
def test_mlflow_run_names_say_what_ran(tracked: Tracked) -> None:
    by_label = {name.split(" ")[0]: name for name in tracked.names.values()}
    assert set(by_label) == {"all", "fpca"}, f"run names do not start with the stages they ran: {by_label}"
    assert "fpca.n_components=3" in by_label["fpca"] and "fpca.n_components" not in by_label["all"], by_label


def _open_artifacts(page: Any, ui: UI, tracked: Tracked) -> None:
    """The ``+stage=all`` run's Artifacts tab (by its address: where the UI opens is checked on its own)."""
    page.goto(f"{ui.base}/#/experiments/{tracked.experiment_id}/runs/{tracked.first_run}/artifacts")


@pytest.mark.slow
@needs_browser
def test_mlflow_previews_a_figure_and_the_rendered_report(mlflow_ui: UI, tracked: Tracked, context: Any,
                                                          tmp_path: Path) -> None:
    page = context.new_page()
    try:
        _open_artifacts(page, mlflow_ui, tracked)
        page.get_by_text("fig4_explained_variance.png", exact=True).first.click()
        page.wait_for_function("Array.from(document.images).some(i => i.src.startsWith('blob:') && i.complete "
                               "&& i.naturalWidth > 200)", timeout=TIMEOUT_MS)
        page.screenshot(path=tmp_path / "mlflow_figure.png")
        page.get_by_text("evaluate", exact=True).first.click()
        page.get_by_text("report.md", exact=True).first.click()
        # Rendered Markdown: the report's title is a heading, and no table's pipes are left as text.
        title = (tracked.run_dir / "evaluate" / "report.md").read_text().splitlines()[0]
        assert title.startswith("# "), title
        shown = title[2:].split("`")[0].strip()  # up to the first code span (rendered as code)
        page.wait_for_function(f"Array.from(document.querySelectorAll('h1')).some(h => h.innerText.startsWith("
                               f"{shown!r})) && !document.body.innerText.includes('|---')", timeout=TIMEOUT_MS)
        page.screenshot(path=tmp_path / "mlflow_report.png")
    finally:
        page.close()


@pytest.mark.slow
@needs_browser
def test_mlflow_lists_the_recordings_as_artifacts(mlflow_ui: UI, tracked: Tracked, context: Any,
                                                  tmp_path: Path) -> None:
    page = context.new_page()
    try:
        _open_artifacts(page, mlflow_ui, tracked)
        page.get_by_text("fig4_explained_variance.png", exact=True).first.wait_for()
        page.screenshot(path=tmp_path / "mlflow_artifacts.png")
        for name in ("synth.rrd", "evaluate.rrd"):
            assert page.get_by_text(name, exact=True).count(), f"{name} is not among the run's artifacts"
    finally:
        page.close()


# ---------------------------------------------------------------- Rerun web viewer


def _viewer_titles(page: Any, folder: Path) -> list[str]:
    """The view names of the blueprint the viewer holds (``save_blueprint()``, read back from a file);
    none while no recording is active yet."""
    data = page.evaluate("() => { try { return Array.from(window._handle.save_blueprint()); } "
                         "catch (e) { return null; } }")
    if data is None:
        return []
    path = folder / "viewer_blueprint.rbl"
    path.write_bytes(bytes(data))
    return [name for row in stored_components(path, "blueprint").values()
            for name in row.get("ViewBlueprint:display_name", [])]


def _missing_titles(titles: list[str], wanted: list[str]) -> list[str]:
    return [w for w in wanted if not any(re.fullmatch(w, t) or t == w for t in titles)]


def _off_machine(message: Any) -> bool:
    """A console error about a request this machine does not answer (fonts, telemetry, update checks: blocked)."""
    location = message.location.get("url", "") if message.location else ""
    return not browser.on_this_machine(location) or "Failed to fetch" in message.text \
        or "net::ERR_FAILED" in message.text


@pytest.mark.slow
@needs_browser
@pytest.mark.parametrize("stage", list(RECORDINGS))
def test_rerun_web_viewer_loads_the_stage_recording(stage: str, tracked: Tracked, context: Any,
                                                    tmp_path: Path) -> None:
    file, wanted = RECORDINGS[stage]
    path = tracked.run_dir / file
    assert path.exists(), f"{stage}: no recording {path}"
    stamp = recording_stamp(path)
    assert stamp is not None
    web, grpc = browser.free_port(), browser.free_port()
    cmd = [sys.executable, "-m", "rerun", "--web-viewer", "--serve-web", str(path), "--bind", browser.HOST,
           "--web-viewer-port", str(web), "--port", str(grpc), "--hide-welcome-screen"]
    proxy = quote(f"rerun+http://{browser.HOST}:{grpc}/proxy", safe="")
    with browser.serve(cmd, f"http://{browser.HOST}:{web}/", tmp_path / "rerun.log", timeout_s=60) as server:
        page = context.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" and not _off_machine(m) else None)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        try:
            page.goto(f"{server.url}?url={proxy}")
            page.wait_for_function("window._handle !== undefined", timeout=TIMEOUT_MS)
            deadline = time.monotonic() + TIMEOUT_MS / 1000
            titles: list[str] = []
            while time.monotonic() < deadline:  # the blueprint arrives with the recording's stream
                titles = _viewer_titles(page, tmp_path)
                if not _missing_titles(titles, wanted):
                    break
                time.sleep(2)
            page.screenshot(path=tmp_path / f"rerun_{stage}.png")
            assert not page.evaluate("() => window._handle.has_panicked()"), \
                page.evaluate("() => window._handle.panic_message()")
            overlay = page.locator("#center_text")
            assert not overlay.is_visible(), f"error overlay: {overlay.inner_text()}"
            state = bytes(page.evaluate("() => Array.from(window._handle.viewer_state())")).decode("latin-1")
            assert f"recording_id={stamp[1]}" in state, f"{stage}: the viewer's active recording is not {file}"
            assert not _missing_titles(titles, wanted), f"{stage}: panels {titles}, wanted {wanted}"
            assert not errors, errors[:5]
        finally:
            page.close()
    _assert_drawn(tmp_path / f"rerun_{stage}.png")


def _assert_drawn(png: Path) -> None:
    """The screenshot shows drawn panels, not a blank or single-colour canvas."""
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
    assert pixels.std() > 5.0, f"{png.name}: the canvas looks blank"
    assert len(np.unique(pixels.astype(np.uint8))) > 32, f"{png.name}: too few shades for drawn plots"


def test_a_served_process_group_is_gone_after_the_block(tmp_path: Path) -> None:
    port = browser.free_port()
    # The server's own child stands for a web server's workers: it must end with the group.
    cmd = [sys.executable, "-c", "import subprocess, sys; subprocess.Popen([sys.executable, '-c', "
           "'import time; time.sleep(600)']); import runpy; sys.argv = ['http.server', '--bind', "
           f"'{browser.HOST}', '{port}']; runpy.run_module('http.server', run_name='__main__')"]
    with browser.serve(cmd, f"http://{browser.HOST}:{port}/", tmp_path / "server.log", timeout_s=30) as server:
        group = server.process.pid
        assert os.getpgid(group) == group  # a process group of its own
    deadline = time.monotonic() + 10  # the orphaned child is killed at once; its reaping may take a moment
    while _group_alive(group) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(group), f"process group {group} outlived the with block"


def _group_alive(group: int) -> bool:
    """Whether a process of ``group`` still runs (zombies waiting to be reaped do not count)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == group and fields[0] != "Z":
            return True
    return False


def test_a_server_that_exits_early_is_reported_with_its_output(tmp_path: Path) -> None:
    cmd = [sys.executable, "-c", "import sys; print('no such store'); sys.exit(3)"]
    with pytest.raises(RuntimeError, match=r"exited with 3 .*\n.*no such store"), \
            browser.serve(cmd, f"http://{browser.HOST}:{browser.free_port()}/", tmp_path / "server.log"):
        pass
