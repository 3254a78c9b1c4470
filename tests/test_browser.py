"""The report and a Meshcat recording, opened in a real headless browser (Debian's Chromium).

Chromium is driven over the Chrome DevTools protocol (``websocket-client``); ``.ci/run`` installs
Chromium from Debian's packages. Without ``/usr/bin/chromium`` these tests skip, except under
``CI=true``, where a missing browser fails them.

* Report (``reproduce --quick``): every ``<img>`` loaded (``naturalWidth > 0``), no script error or
  failed resource, unique ids and every section in the table of contents (as the DOM has them).
* Recording (``simulate --plant arm --meshcat-html FILE``): no script error, WebGL renders, and each of
  the arm, the panel and the laser rays changes the screenshot where it is drawn: hiding it (and only
  it) changes enough pixels, so it was on screen and not blank.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from ptp_drake.cli import main

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
#: The browser's flags: headless, no sandbox (root in CI), no GPU, nothing phoned home.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
WIDTH, HEIGHT = 1280, 800

pytestmark = pytest.mark.slow


def _require_chromium() -> None:
    if os.path.exists(CHROMIUM) and os.access(CHROMIUM, os.X_OK):
        return
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"CI: {CHROMIUM} is missing; .ci/run installs Debian's chromium")
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")


class Browser:
    """One headless Chromium with a fresh profile, one page, spoken to over the DevTools protocol."""

    def __init__(self, profile: Path):
        import websocket  # the test extra pins websocket-client

        args = [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0"]
        args += [f"--window-size={WIDTH},{HEIGHT}", "--hide-scrollbars", "about:blank"]
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        port_file = profile / "DevToolsActivePort"
        t0 = time.monotonic()
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() - t0 > 60:
                err = self.proc.stderr.read().decode(errors="replace")[-2000:] if self.proc.stderr else ""
                self.proc.kill()
                raise RuntimeError(f"chromium did not start: {err}")
            time.sleep(0.1)
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
            (page,) = [p for p in json.load(r) if p["type"] == "page"]
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
        self.events: list[dict] = []
        self._id = 0
        for domain in ("Page", "Runtime", "Log"):
            self.send(f"{domain}.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT, deviceScaleFactor=1, mobile=False)

    def send(self, method: str, **params) -> dict:
        """One DevTools command; events that arrive meanwhile are kept in ``events``."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def open(self, path: Path) -> None:
        """Navigate to a local file and wait for its load event."""
        self.events.clear()
        self.send("Page.navigate", url=path.resolve().as_uri())
        t0 = time.monotonic()
        while not any(e.get("method") == "Page.loadEventFired" for e in self.events):
            if time.monotonic() - t0 > 120:
                raise TimeoutError(f"{path}: no load event")
            self.events.append(json.loads(self.ws.recv()))

    def eval(self, expression: str):
        """The value of a JavaScript expression (promises awaited)."""
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:80]}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def errors(self) -> list[str]:
        """Uncaught exceptions, console errors and error log entries (failed loads) since ``open``."""
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(p["exceptionDetails"].get("exception", {}).get("description", str(p)))
            elif m == "Runtime.consoleAPICalled" and p.get("type") == "error":
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
                out.append(f"{p['entry'].get('url', '')}: {p['entry']['text']}")
        return out

    def screenshot(self) -> np.ndarray:
        """The viewport as an (H, W, 3) float array in [0, 1]."""
        import matplotlib.image as mpimg

        png = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        return mpimg.imread(io.BytesIO(png), format="png")[..., :3]

    def close(self) -> None:
        """End the browser (this process only)."""
        try:
            self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


@pytest.fixture(scope="module")
def browser():
    _require_chromium()
    with tempfile.TemporaryDirectory(prefix="ptp-chromium-") as profile:
        b = Browser(Path(profile))
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    assert main(["reproduce", "--quick", "--quiet", "--out", str(d)]) == 0
    return d


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("arm")
    html = d / "recording.html"
    args = ["simulate", "--plant", "arm", "--scenario", "coarse", "--features", "corrected", "--duration", "2"]
    rc = main([*args, "--no-plots", "--meshcat-html", str(html), "--out", str(d)])
    assert rc in (0, 1) and html.is_file()  # 1: still converging after 2 s
    return html


def test_report_images_load_without_errors(browser, report_dir):
    from test_report_html import check_page

    browser.open(report_dir / "index.html")
    images = browser.eval(
        "Promise.all([...document.images].map(i => i.decode().catch(() => null)))"
        ".then(() => [...document.images].map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]))"
    )
    pngs = sorted(p.relative_to(report_dir).as_posix() for p in report_dir.rglob("*.png"))
    assert len(images) >= 30 and sorted(src for src, _, _ in images) == pngs  # every PNG written is shown
    assert [src for src, complete, w in images if not (complete and w > 0)] == []
    assert browser.errors() == []
    # the DOM the browser built: unique ids and a table of contents with every section
    ids = browser.eval("[...document.querySelectorAll('[id]')].map(e => e.id)")
    assert len(ids) == len(set(ids))
    sections = browser.eval("[...document.querySelectorAll('section')].map(s => s.id)")
    toc = browser.eval("[...document.querySelectorAll('nav#contents a')].map(a => a.getAttribute('href'))")
    assert toc == [f"#{s}" for s in sections] and "differences" in sections
    check_page(browser.eval("document.documentElement.outerHTML"))


#: Meshcat paths of what the recording must show, and the fewest pixels each must cover at 1280x800.
SHOWN = {
    "arm": (["drake", "visualizer", "ptp_arm"], 400),
    "panel": (["drake", "visualizer", "panel"], 400),
    "rays": (["lasers"], 40),
}


def _render(browser, hidden: list[str] | None = None) -> np.ndarray:
    """Screenshot of the recording's last frame, with the object at ``hidden`` invisible."""
    browser.eval(
        f"""(() => {{
        for (const [p, _] of Object.values({json.dumps(SHOWN)}))
            viewer.scene_tree.find(p).object.visible = true;
        const h = {json.dumps(hidden)};
        if (h) viewer.scene_tree.find(h).object.visible = false;
        viewer.animator.pause();
        viewer.animator.seek(viewer.animator.duration);
        viewer.render();
        return new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))));
    }})()"""
    )
    return browser.screenshot()


def test_meshcat_recording_shows_arm_panel_and_rays(browser, recording):
    browser.open(recording)
    assert browser.eval("typeof viewer") == "object"
    gl = browser.eval("!!document.createElement('canvas').getContext('webgl2')")
    assert gl, "no WebGL in the headless browser"
    assert browser.eval("viewer.animator.duration") > 1.0  # the 2 s run was recorded
    full = _render(browser)
    assert np.ptp(full) > 0.3  # not a blank page
    again = _render(browser)
    assert np.abs(full - again).max() < 1e-6  # the frame is deterministic, so differences below are the object
    for name, (path, min_px) in SHOWN.items():
        without = _render(browser, path)
        changed = int((np.abs(full - without).max(axis=2) > 0.08).sum())
        assert changed >= min_px, f"{name}: hiding it changes {changed} pixels (< {min_px}): not on screen"
    assert browser.errors() == []
