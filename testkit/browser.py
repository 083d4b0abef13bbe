"""Servers and a headless browser for the browser tests (tests/test_browser.py).

:func:`serve` starts a server command on this machine's loopback address, waits until its URL
answers and stops the server's whole process group when the ``with`` block ends, whatever
happened inside it. :func:`chromium` launches Debian's Chromium through Playwright (Playwright's
own browser download is not used) and closes it likewise. :func:`missing` names what a browser
test lacks (Playwright, Chromium), for its skip reason.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HOST = "127.0.0.1"
#: Where Debian's ``chromium`` package installs the browser (``apt-get install chromium``).
CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
#: Chromium switches: software rendering for the Rerun viewer's WebGL canvas on a machine without a
#: GPU, and the accessibility tree built from the start (egui's AccessKit nodes reach the DOM only then).
CHROMIUM_ARGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                 "--force-renderer-accessibility")


def chromium_path() -> str | None:
    """Debian's Chromium binary, or None when it is not installed."""
    for path in CHROMIUM_PATHS:
        if Path(path).exists():
            return path
    return shutil.which("chromium")


def missing() -> list[str]:
    """What a browser test needs and this machine lacks, each with how to install it."""
    out = []
    if importlib.util.find_spec("playwright") is None:
        out.append("the Python package playwright (pip install playwright)")
    if chromium_path() is None:
        out.append(f"Chromium at {' or '.join(CHROMIUM_PATHS)} (apt-get install chromium)")
    return out


def on_this_machine(url: str) -> bool:
    """Whether ``url`` points at this machine (loopback), or at no host at all (``blob:``, ``data:``)."""
    host = urllib.parse.urlsplit(url).hostname
    return host is None or host in (HOST, "localhost", "::1")


def free_port() -> int:
    """A TCP port on the loopback address that nothing listens on at the time of the call."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


@dataclass(frozen=True)
class Server:
    """A running server: the URL it answers on, its process and the file its output goes to."""

    url: str
    process: subprocess.Popen[bytes]
    log: Path

    def output(self, tail: int = 4000) -> str:
        """The last ``tail`` characters the server printed (stdout and stderr)."""
        return self.log.read_text(errors="replace")[-tail:] if self.log.exists() else ""


def wait_until_answers(url: str, process: subprocess.Popen[bytes], timeout_s: float, log: Path) -> None:
    """Poll ``url`` until it answers with any HTTP status.

    Raises
    ------
    RuntimeError
        The process exited first, or ``timeout_s`` passed; the message carries the server's last output.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"{process.args!r} exited with {process.returncode} before {url} answered:\n"
                               f"{log.read_text(errors='replace')[-4000:]}")
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except urllib.error.HTTPError:
            return  # it answers (an error page is still an answer)
        except (urllib.error.URLError, OSError):
            pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"{url} did not answer within {timeout_s:.0f} s ({process.args!r}):\n"
                               f"{log.read_text(errors='replace')[-4000:]}")
        time.sleep(0.25)


def stop(process: subprocess.Popen[bytes], grace_s: float = 10.0) -> None:
    """End ``process`` and every process it started (its own process group): SIGTERM, then SIGKILL."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(grace_s)
    # Children that outlived their parent (a web server's workers) are still in the group.
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait()


@contextlib.contextmanager
def serve(command: list[str], url: str, log: Path, *, timeout_s: float = 120.0,
          env: dict[str, str] | None = None, cwd: Path | None = None) -> Iterator[Server]:
    """Run ``command`` in a process group of its own until ``url`` answers; stop the group on exit.

    Parameters
    ----------
    command
        The server's command line; it must listen on :data:`HOST` (loopback only).
    url
        What to poll until the server is ready (e.g. ``http://127.0.0.1:<port>/``).
    log
        File that takes the server's stdout and stderr (read it with :meth:`Server.output`).
    timeout_s
        How long the server may take to answer.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   start_new_session=True, env=env, cwd=cwd)
    try:
        wait_until_answers(url, process, timeout_s, log)
        yield Server(url, process, log)
    finally:
        stop(process)


@contextlib.contextmanager
def chromium(*, viewport: tuple[int, int] = (1600, 1000)) -> Iterator[Any]:
    """A Playwright browser context on Debian's headless Chromium; closed (with the browser) on exit.

    Yields a ``playwright.sync_api.BrowserContext``; open pages with ``context.new_page()``.
    """
    from playwright.sync_api import sync_playwright

    path = chromium_path()
    if path is None:
        raise RuntimeError(f"no Chromium at {' or '.join(CHROMIUM_PATHS)}: apt-get install chromium")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=path, headless=True, args=list(CHROMIUM_ARGS))
        try:
            context = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
            # Pages may ask for fonts, telemetry or release checks elsewhere; only this machine is reached.
            context.route("**/*", lambda route: route.continue_() if on_this_machine(route.request.url)
                          else route.abort())
            try:
                yield context
            finally:
                context.close()
        finally:
            browser.close()
