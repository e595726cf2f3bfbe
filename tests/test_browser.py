"""Notebook 06 in a real browser: JupyterLab under headless Chromium, driven by Playwright.

The test starts a JupyterLab server on a free localhost port, with its runtime, config, settings
and workspace directories in a temporary folder, and opens a copy of
``notebooks/06_tuning_with_widgets.ipynb`` there, stripped of its outputs and saved widget state,
so that everything the browser shows comes from the live kernel and the committed notebook is
never touched. It runs every cell from the Run menu, waits for the kernel to finish, presses a key
on the handle of a weight slider of the tuning panel, and checks what a learner would see: the
slider's readout moves, the status line goes through "reusing the built solver ..." to "reused
the built solver; ...", and the panel's two figures are drawn again, with new bytes.

Debian's ``chromium`` is used (Playwright's own browser download is not needed). The test is
skipped when the ``playwright`` package or the Chromium binary is missing. Set
``QUADLAB_BROWSER_SCREENSHOT=/some/file.png`` to keep a picture of the panel after the redraw.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import nbformat
import pytest
from _browser import launch_chromium, skip_without_chromium

from quadlab.widgets import REUSING

sync_api = pytest.importorskip(
    "playwright.sync_api",
    reason="the playwright package is not installed (pip install -e '.[dev]')",
)

skip_without_chromium(allow_module_level=True)

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "06_tuning_with_widgets.ipynb"
SLIDER = "Q velocity"  # a weight: the change reuses the built solver, one flight to wait for
STATUS_DONE = "reused the built solver;"
STATUS_BUSY = REUSING  # shown while the flight is flown

# Time budgets [s], each a ceiling for a failure; a passing run takes 30-40 s on two busy cores,
# most of it Run All (about a dozen closed-loop flights).
SERVER_START = 30.0
PAGE_READY = 45.0
RUN_ALL = 120.0
REDRAW = 45.0
SERVER_STOP = 20.0


@dataclass
class Server:
    """A running JupyterLab: its process, address, token and log."""

    process: subprocess.Popen
    url: str
    token: str
    log: Path

    def api(self, path: str, method: str = "GET", timeout: float = 5.0):
        """The decoded JSON answer of a REST call (None for an empty body)."""
        request = urllib.request.Request(
            f"{self.url}{path}", method=method, headers={"Authorization": f"token {self.token}"}
        )
        with urllib.request.urlopen(request, timeout=timeout) as answer:  # only to 127.0.0.1
            body = answer.read()
        return json.loads(body) if body else None

    def log_tail(self, chars: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-chars:] if self.log.exists() else ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stripped_copy(source: Path, folder: Path) -> Path:
    """A copy of the notebook without outputs, execution counts or saved widget state."""
    nb = nbformat.read(source, as_version=4)
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    target = folder / source.name
    nbformat.write(nb, target)
    return target


def _lab_settings(folder: Path) -> Path:
    """User settings: every cell in the DOM (no windowing), and no news or update checks."""
    settings = {
        "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
        "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
            "fetchNews": "false",
            "checkForUpdates": False,
        },
    }
    for name, values in settings.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(values))
    return folder


def _wait_until_up(server: Server) -> None:
    deadline = time.monotonic() + SERVER_START
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            pytest.fail(f"JupyterLab exited with {server.process.returncode}:\n{server.log_tail()}")
        with contextlib.suppress(OSError, urllib.error.URLError):
            server.api("/api/status", timeout=2.0)
            return
        time.sleep(0.5)
    pytest.fail(f"JupyterLab did not answer within {SERVER_START:.0f} s:\n{server.log_tail()}")


def _stop(server: Server) -> None:
    """Shut the server down (it shuts its kernels down first); terminate, then kill, if stuck."""
    if server.process.poll() is None:
        with contextlib.suppress(OSError, urllib.error.URLError):
            server.api("/api/shutdown", method="POST")
        with contextlib.suppress(subprocess.TimeoutExpired):
            server.process.wait(SERVER_STOP)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if server.process.poll() is not None:
            break
        server.process.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            server.process.wait(SERVER_STOP / 2)


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[Server, Path]]:
    """A JupyterLab serving a stripped copy of notebook 06, stopped afterwards whatever happens."""
    work = tmp_path / "work"
    work.mkdir()
    notebook = _stripped_copy(NOTEBOOK, work)
    dirs = {name: tmp_path / name for name in ("runtime", "config", "data", "ipython")}
    for folder in dirs.values():
        folder.mkdir()
    env = {
        **os.environ,
        "JUPYTER_RUNTIME_DIR": str(dirs["runtime"]),
        "JUPYTER_CONFIG_DIR": str(dirs["config"]),
        "JUPYTER_DATA_DIR": str(dirs["data"]),
        "IPYTHONDIR": str(dirs["ipython"]),
    }
    env.pop("JUPYTER_TOKEN", None)
    port, token = _free_port(), secrets.token_hex(16)
    command = [
        sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.allow_root=True",
        "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
        f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
        f"--LabApp.user_settings_dir={_lab_settings(tmp_path / 'settings')}",
        f"--LabApp.workspaces_dir={tmp_path / 'workspaces'}",
        "--LabApp.news_url=None",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        # A safety net should this process die without stopping the server: idle kernels are
        # culled after 5 minutes, and the idle server stops itself after 10.
        "--MappingKernelManager.cull_idle_timeout=300",
        "--MappingKernelManager.cull_interval=60",
        "--ServerApp.shutdown_no_activity_timeout=600",
    ]
    log = tmp_path / "jupyterlab.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            command, cwd=work, env=env, stdout=out, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    server = Server(process, f"http://127.0.0.1:{port}", token, log)
    try:
        _wait_until_up(server)
        yield server, notebook
    finally:
        _stop(server)


def _wait(page, script: str, what: str, timeout: float, arg=None) -> None:
    """Wait until a JavaScript predicate holds, failing with ``what`` after ``timeout`` seconds."""
    try:
        page.wait_for_function(script, arg=arg, timeout=1e3 * timeout, polling=250)
    except sync_api.TimeoutError:
        prompts = page.evaluate(_PROMPTS)
        indicator = page.evaluate(_INDICATOR)
        pytest.fail(
            f"{what}: not within {timeout:.0f} s (cell prompts {prompts}, kernel {indicator})"
        )


_PROMPTS = """() => [...document.querySelectorAll('.jp-Notebook .jp-CodeCell .jp-InputPrompt')]
    .map(p => p.textContent.trim())"""
_INDICATOR = """() => {
    const s = document.querySelector('.jp-NotebookPanel .jp-Notebook-ExecutionIndicator');
    return s === null ? 'no indicator' : s.dataset.status;
}"""


# The kernel is connected and idle: the status bar says "Python 3 (ipykernel) | Idle". (The
# toolbar's execution indicator alone says "idle" before a kernel is there.)
_KERNEL_IDLE = """() => {
    const s = document.querySelector('.jp-NotebookPanel .jp-Notebook-ExecutionIndicator');
    const bar = [...document.querySelectorAll('#jp-main-statusbar .jp-StatusBar-TextItem')];
    return s !== null && s.dataset.status === 'idle'
        && bar.some(e => /\\(ipykernel\\) \\| Idle$/.test(e.textContent.trim()));
}"""

# Every code cell has run: a number in its prompt, none queued or running ("[*]").
_ALL_RUN = """(n) => {
    const prompts = [...document.querySelectorAll('.jp-Notebook .jp-CodeCell .jp-InputPrompt')];
    return prompts.length === n && prompts.every(p => /\\[\\d+\\]/.test(p.textContent));
}"""

_ERRORS = """() => [...document.querySelectorAll(
    '.jp-Notebook .jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]')]
    .map(e => e.textContent).filter(t => /Traceback|Error/.test(t))"""

# Remember every text the status line shows from now on, and mark the figures drawn so far.
_WATCH = """([status, output]) => {
    window.__statuses = [];
    new MutationObserver(() => window.__statuses.push(status.textContent))
        .observe(status, {childList: true, subtree: true, characterData: true});
    output.querySelectorAll('img').forEach(img => { img.dataset.old = '1'; });
}"""

_REDRAWN = """([status, output, done]) => {
    const imgs = [...output.querySelectorAll('img')];
    return status.textContent.startsWith(done) && imgs.length === 2
        && imgs.every(img => !img.dataset.old && img.complete && img.naturalWidth > 0);
}"""


def _open_and_run_all(page, server: Server, notebook: Path) -> None:
    """Open the notebook, wait for its kernel, then Run > Run All Cells and wait for the end."""
    n_code_cells = sum(c.cell_type == "code" for c in nbformat.read(notebook, as_version=4).cells)
    page.goto(
        f"{server.url}/lab/tree/{notebook.name}?reset&token={server.token}",
        timeout=1e3 * PAGE_READY,
    )
    _wait(page, _KERNEL_IDLE, "notebook open with an idle kernel", PAGE_READY)
    page.locator(".lm-MenuBar-itemLabel", has_text=re.compile(r"^Run$")).click()
    page.locator(".lm-Menu-itemLabel", has_text=re.compile(r"^Run All Cells$")).click()
    _wait(page, _ALL_RUN, "every cell of notebook 06 run", RUN_ALL, arg=n_code_cells)
    _wait(page, _KERNEL_IDLE, "the kernel idle after Run All", REDRAW)
    errors = page.evaluate(_ERRORS)
    assert not errors, f"cells raised:\n{errors}"


@dataclass
class PanelView:
    """What the browser shows of the tuning panel: the status line, the output, one slider."""

    status: object
    output: object
    slider: object

    @classmethod
    def find(cls, page) -> PanelView:
        # The panel is the one box with the controls (an HBox) and an Output among its children.
        panel = page.locator(".widget-vbox:has(> .widget-hbox):has(> .widget-output)")
        panel.wait_for(timeout=1e3 * REDRAW)
        assert panel.count() == 1, "one tuning panel in the notebook"
        slider = panel.locator(".widget-hslider").filter(has=page.get_by_text(SLIDER, exact=True))
        return cls(
            status=panel.locator(":scope > .widget-html .widget-html-content"),
            output=panel.locator(":scope > .widget-output"),
            slider=slider,
        )

    def seen(self) -> dict:
        """The status text, the figures' sources, the output's text and the slider's readout."""
        return {
            "status": self.status.inner_text(),
            "figures": [img.get_attribute("src") for img in self.output.locator("img").all()],
            "text": self.output.inner_text(),
            "readout": self.slider.locator(".widget-readout").inner_text(),
        }

    def move_slider(self, page) -> list[str]:
        """Press PageDown on the slider's handle; the status texts shown until the redraw."""
        handles = [self.status.element_handle(), self.output.element_handle()]
        page.evaluate(_WATCH, handles)
        handle = self.slider.locator(".noUi-handle")
        handle.scroll_into_view_if_needed()
        handle.focus()
        handle.press("PageDown")  # five steps of 0.1 in log10: q_vel from 20 to about 6.3
        _wait(page, _REDRAWN, "the panel redrawn", REDRAW, arg=[*handles, STATUS_DONE])
        return page.evaluate("() => window.__statuses")


def test_notebook_06_panel_redraws_in_a_browser_when_a_slider_moves(lab):
    server, notebook = lab
    console: list[str] = []
    with launch_chromium() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.set_default_timeout(30e3)
        page.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
        _open_and_run_all(page, server, notebook)
        view = PanelView.find(page)
        before = view.seen()
        statuses = view.move_slider(page)
        after = view.seen()
        if shot := os.environ.get("QUADLAB_BROWSER_SCREENSHOT"):
            view.output.locator("xpath=..").screenshot(path=shot)

    assert before["status"].startswith("rebuilt the NLP"), before["status"]
    assert len(before["figures"]) == 2, "the flight and the thrusts"
    assert all(src.startswith("data:image/png;base64,") for src in before["figures"])
    assert float(after["readout"]) < float(before["readout"]), (before["readout"], after)
    # The status line says what it does while it flies, then what it did and how long it took.
    assert any(s.startswith(STATUS_BUSY) for s in statuses), statuses
    assert statuses[-1] == after["status"] and after["status"].startswith(STATUS_DONE), statuses
    assert re.search(r"change to redrawn figure: \d+\.\d\d s$", after["status"]), after["status"]
    # Both figures are drawn again (new image elements, see _REDRAWN) with new pixels.
    assert len(after["figures"]) == 2
    assert all(a != b for a, b in zip(before["figures"], after["figures"], strict=True))
    assert "reached:" in after["text"] and after["text"] != before["text"], after["text"]
    assert not [m for m in console if "widget" in m.lower()], console
