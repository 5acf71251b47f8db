"""Load the report in headless Chromium: no console error, no network request, every figure drawn.

Chromium is driven over the DevTools protocol on --remote-debugging-pipe (fds 3 and 4, messages
separated by NUL): stdlib only, no port to open, no driver whose version must match the browser,
and the same events (console, exceptions, log entries, every network request) that WebDriver's
logs would give.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import importlib.util
import json
import os
import re
import select
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = os.environ.get("REACHCAST_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--remote-debugging-pipe", "--window-size=1280,2000")

_spec = importlib.util.spec_from_file_location(
    "_report_fixture", Path(__file__).parent.parent / "pipeline" / "test_report.py")
assert _spec and _spec.loader
_fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fixture)


class Browser:
    """One headless Chromium and its DevTools pipe."""

    def __init__(self, user_data_dir: Path) -> None:
        to_chrome_r, self._w = os.pipe()
        self._r, from_chrome_w = os.pipe()

        def fds() -> None:  # in the child: the pipe ends become fds 3 (commands) and 4 (replies)
            a = fcntl.fcntl(to_chrome_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(from_chrome_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={user_data_dir}", "about:blank"],
            close_fds=False, preexec_fn=fds, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []

    def _recv(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            ready, _, _ = select.select([self._r], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                raise TimeoutError("no reply from chromium")
            chunk = os.read(self._r, 1 << 16)
            if not chunk:
                raise EOFError(f"chromium closed the pipe (exit {self.proc.poll()})")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 20.0) -> dict[str, Any]:
        """Send one command and return its result; events that arrive meanwhile are kept."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._recv(deadline)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_for(self, method: str, timeout: float = 20.0) -> dict[str, Any]:
        """Wait for an event, keeping every event seen."""
        for e in self.events:
            if e.get("method") == method:
                return e
        deadline = time.monotonic() + timeout
        while True:
            e = self._recv(deadline)
            self.events.append(e)
            if e.get("method") == method:
                return e

    def open(self, url: str) -> str:
        """Open `url` in a new tab with console, log and network events on; return the session."""
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        s = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=s)
        self.events.clear()
        self.call("Page.navigate", {"url": url}, session=s)
        self.wait_for("Page.loadEventFired")
        return s

    def evaluate(self, session: str, expression: str) -> Any:
        """Evaluate JS in the page and return its JSON value."""
        r = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                      session=session)
        if "exceptionDetails" in r:
            raise RuntimeError(f"page script failed: {r['exceptionDetails']}")
        return r["result"].get("value")

    def problems(self, page_url: str) -> tuple[list[str], list[str], list[str]]:
        """Return (console errors and exceptions, warnings, requests off the page itself)."""
        errors, warnings, requests = [], [], []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                errors.append(json.dumps(p.get("exceptionDetails", {}))[:300])
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                errors.append(" ".join(str(a.get("value")) for a in p.get("args", [])))
            elif m == "Runtime.consoleAPICalled" and p.get("type") == "warning":
                warnings.append(" ".join(str(a.get("value")) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                errors.append(p["entry"].get("text", ""))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "warning":
                warnings.append(p["entry"].get("text", ""))
            elif m == "Network.requestWillBeSent" and p["request"]["url"] != page_url:
                requests.append(p["request"]["url"])
        return errors, warnings, requests

    def close(self) -> None:
        """Close the browser and reap it."""
        with contextlib.suppress(OSError, TimeoutError, EOFError, RuntimeError):
            self.call("Browser.close", timeout=5)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Browser]:
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but Chromium is missing at {CHROMIUM} (apt-get install "
                        "chromium chromium-driver)")
        pytest.skip(f"Chromium not installed at {CHROMIUM} and CI not set")
    b = Browser(tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield b
    finally:
        b.close()


# Every figure: its SVG is laid out with a non-zero box and holds drawn marks.
FIGURES_JS = """(() => Array.from(document.querySelectorAll('figure.fig')).map(f => {
  const svg = f.querySelector('svg');
  const box = svg ? svg.getBoundingClientRect() : {width: 0, height: 0};
  const marks = svg ? svg.querySelectorAll('polyline, circle, rect, line').length : 0;
  let inner = 0;
  if (svg) { for (const el of svg.querySelectorAll('polyline, circle, g.cell')) {
    const b = el.getBoundingClientRect(); if (b.width > 0 || b.height > 0) inner++; } }
  return {id: f.dataset.figure, w: box.width, h: box.height, marks, inner,
          ready: svg && svg.classList.contains('s3d') ? svg.dataset.ready === '1' : null};
}))()"""


def test_report_loads_offline_with_every_figure_drawn(browser: Browser, tmp_path: Path) -> None:
    """file:// load: no console error, no request but the page, each figure non-empty."""
    _fixture.write_fixture(tmp_path)
    html = _fixture.build(tmp_path)
    expected = sorted(set(re.findall(r'data-figure="([^"]+)"', html)))
    assert len(expected) >= 13  # 2 fraction, 4 end-point, 3 loss, 4 heatmap figures
    url = (tmp_path / "reports" / "index.html").as_uri()
    s = browser.open(url)
    figs = browser.evaluate(s, FIGURES_JS)
    assert sorted(f["id"] for f in figs) == expected
    for f in figs:
        assert f["w"] > 100 and f["h"] > 100, f
        assert f["marks"] >= 4 and f["inner"] >= 1, f
        assert f["ready"] in (None, True), f
    assert browser.evaluate(s, "document.title") == "test report"
    assert browser.evaluate(s, "document.querySelectorAll('script:not([type])').length") == 1
    assert "<script>alert(1)</script>" in browser.evaluate(s, "document.body.innerText")

    # Drag the first 3D scatter: its view and its points move.
    before = browser.evaluate(s, """(() => { const g = document.querySelector('svg.s3d');
      g.scrollIntoView(); const r = g.getBoundingClientRect();
      return [r.x + r.width / 2, r.y + r.height / 2, g.dataset.view,
              g.querySelector('circle.p').getAttribute('cx')]; })()""")
    x, y = before[0], before[1]
    for kind, dx in (("mousePressed", 0), ("mouseMoved", 60), ("mouseReleased", 60)):
        browser.call("Input.dispatchMouseEvent", {"type": kind, "x": x + dx, "y": y + dx / 3,
                                                  "button": "left", "buttons": 1,
                                                  "clickCount": 1}, session=s)
    after = browser.evaluate(s, """(() => { const g = document.querySelector('svg.s3d');
      return [g.dataset.view, g.querySelector('circle.p').getAttribute('cx')]; })()""")
    assert after[0] != before[2] and after[1] != before[3], (before, after)

    shot = browser.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True},
                        session=s)
    out = os.environ.get("REACHCAST_SCREENSHOT")
    if out:
        Path(out).write_bytes(base64.b64decode(shot["data"]))
    errors, warnings, requests = browser.problems(url)
    assert errors == [] and warnings == [] and requests == [], (errors, warnings, requests)


def test_checker_sees_errors_and_requests(browser: Browser, tmp_path: Path) -> None:
    """The same checks catch a console error and a request off the page (they can fail)."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><title>bad</title><img src='http://127.0.0.1:9/x.png'>"
                   "<script>console.error('broken figure')</script>")
    url = bad.as_uri()
    browser.open(url)
    errors, _, requests = browser.problems(url)
    assert any("broken figure" in e for e in errors), errors
    assert "http://127.0.0.1:9/x.png" in requests, requests


TEMPLATE = Path(__file__).resolve().parents[2] / "reports" / "plots_template.html"


def test_dvc_plots_template_renders_offline(browser: Browser, tmp_path: Path) -> None:
    """`dvc plots show --html-template reports/plots_template.html` draws with no request."""
    import sys

    assert TEMPLATE.exists(), "run: python -m stages.plots.dvc_template"
    env = dict(os.environ, DVC_NO_ANALYTICS="1",
               DVC_SITE_CACHE_DIR=str(tmp_path / ".dvc" / "site-cache"))
    dvc = str(Path(sys.executable).with_name("dvc"))
    for cmd in (["git", "init", "-q"], [dvc, "init", "-q"]):
        subprocess.run(cmd, cwd=tmp_path, env=env, check=True, capture_output=True)
    (tmp_path / "curve.json").write_text(json.dumps(
        [{"fraction": i / 10, "mean_cm": 12.0 - i} for i in range(1, 11)]))
    (tmp_path / "dvc.yaml").write_text(
        "plots:\n  - curve.json:\n      x: fraction\n      y: mean_cm\n      template: linear\n")
    subprocess.run([dvc, "plots", "show", "--html-template", str(TEMPLATE), "-o", "out"],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=60)
    page = tmp_path / "out" / "index.html"
    assert "cdn.jsdelivr" not in page.read_text()
    url = page.as_uri()
    s = browser.open(url)
    drawn = ""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not drawn:  # vega renders asynchronously
        drawn = browser.evaluate(s, """(() => { const c = document.querySelector(
            '.vega-embed canvas, .vega-embed svg'); return c && c.getBoundingClientRect().width
            > 100 ? c.tagName : ''; })()""")
        time.sleep(0.1)
    assert drawn in ("CANVAS", "svg"), drawn
    errors, warnings, requests = browser.problems(url)
    # vega logs benign warnings (an empty hover selection's extent, the spec's version string)
    assert errors == [] and requests == [], (errors, warnings, requests)


def test_session_page_loads_offline_with_every_plot_drawn(browser: Browser, tmp_path: Path) -> None:
    """A session quality page: no console error, no request, each plot laid out and drawn."""
    spec = importlib.util.spec_from_file_location(
        "_session_fixture", Path(__file__).with_name("test_session.py"))
    assert spec and spec.loader
    fixture = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fixture)
    fixture.write_sessions(tmp_path)
    fixture.build(tmp_path)
    url = (tmp_path / "reports" / "sessions" / "p01-reach.html").as_uri()
    s = browser.open(url)
    figs = browser.evaluate(s, """(() => Array.from(document.querySelectorAll('figure.fig')).map(
      f => { const svg = f.querySelector('svg'); const box = svg.getBoundingClientRect();
        let drawn = 0; for (const el of svg.querySelectorAll('polyline, rect:not(.frame)')) {
          const b = el.getBoundingClientRect(); if (b.width > 0 && b.height > 0) drawn++; }
        return {id: f.dataset.figure, w: box.width, h: box.height, drawn}; }))()""")
    assert [f["id"] for f in figs] == ["timeline", "head", "hand-position", "hand-speed"]
    for f in figs:
        assert f["w"] > 500 and f["h"] > 100 and f["drawn"] >= 1, f
    assert browser.evaluate(s, "document.title") == "session p01-reach"
    errors, warnings, requests = browser.problems(url)
    assert errors == [] and warnings == [] and requests == [], (errors, warnings, requests)


def _issue29_fixture(root: Path, *, measured_on: str) -> None:
    """The report fixture plus what point 8 of issue 29 reads: bench targets met and not, the
    run's splits, a poses session without cameras, and a params line wider than the page."""
    _fixture.write_fixture(root)
    bench = json.loads((root / "reports" / "bench.json").read_text())
    bench["benchmarks"]["kinematics_fk"] = {"max_abs_diff_fk_vs_pinocchio_m": 1e-12}  # <= 1e-9
    bench["benchmarks"]["executor"] = {"speedup_2_over_1_processes": 1.2}  # < 1.7: not met
    bench["benchmarks"]["repro"] = {"total_s": 687.9, "target_s": 900.0}
    (root / "reports" / "bench.json").write_text(json.dumps(bench))
    folds = {"seed": [{"name": "seed", "train": ["s01/1", "s01/2", "s01/3"], "test": ["s01/4"],
                       "val": []}],
             "lpo": [{"name": f"lpo-{p}", "train": ["a"] * n, "test": ["b"] * (5 - n), "val": []}
                     for p, n in (("p01", 3), ("p02", 4))]}
    keys = [f"p01-poses/{pose}/{rep}" for pose in (1, 2) for rep in (1, 2)]  # poses 1-2 only
    motion = {"seed": [{"name": n, "poses": list(range(1, k + 1)), "train": keys[:3],
                        "val": [], "test": keys[3:]}
                       for k, n in enumerate(("poses1", "poses1-2", "poses1-3", "poses1-4",
                                              "poses1-5"), 1)]}
    motion["seed"][0]["train"] = motion["seed"][0]["test"] = keys[:1]
    (root / "data" / "datasets" / "splits.json").write_text(json.dumps({"reach": folds,
                                                                         "motion": motion}))
    poses = root / "data" / "interim" / "p01-poses"
    poses.mkdir(parents=True)
    (poses / "manifest.json").write_text(json.dumps({
        "session": "p01-poses", "recording": "data/raw/p01-poses.mcap", "roles": {},
        "roles_missing": ["face_image", "hand_image", "joints"], "salvage": {}}))
    import polars as pl

    pl.DataFrame({"time_ns": [1, 2], "trial": [1, 1], "event": ["start", "end"],
                  "pose": [1, 1], "repetition": [1, 1]}).write_parquet(poses / "trials.parquet")
    metrics = root / "reports" / "metrics" / "traj_mlp.json"
    m = json.loads(metrics.read_text())
    test = m["protocols"]["seed"]["fractions"]["1.0"]["test"]
    test["mean_cm_ci95"] = [test["mean_cm"], test["mean_cm"]]  # one test trial: no spread
    metrics.write_text(json.dumps(m))
    params = (root / "params.yaml").read_text()
    (root / "params.yaml").write_text(
        params.replace("report:\n", f"report:\n  figures_measured_on: {measured_on}\n")
        + "long: '" + "x" * 400 + "'\n")


ISSUE29_JS = """(() => {
  const colour = sel => { const e = document.querySelector(sel);
    return e ? [e.textContent, getComputedStyle(e).color] : null; };
  const block = document.querySelector('pre.params'); const pre = block.getBoundingClientRect();
  const notes = {}; for (const id of ['latency', 'search', 'bench']) {
    const n = document.querySelector(`#${id} .elsewhere`); notes[id] = n ? n.innerText : null; }
  const bench = document.querySelector('#bench table.bench');
  const rows = Array.from(document.querySelectorAll('#data table tr')).map(r => r.innerText);
  return {met: colour('#bench .met'), unmet: colour('#bench .unmet'), notes,
          benchShown: !!bench && bench.checkVisibility(),
          caption: document.querySelector('#reach-table p').innerText,
          reach: document.querySelector('#reach-table table').innerText,
          preRight: pre.right, page: document.documentElement.clientWidth,
          preHidden: block.scrollWidth - block.clientWidth,
          wide: document.documentElement.scrollWidth, problems: rows,
          heat: Array.from(document.querySelectorAll('#forecast figure svg'))[0]
            .textContent}; })()"""


@pytest.mark.parametrize("same_size", [True, False])
def test_issue29_colours_captions_sources_and_problems(browser: Browser, tmp_path: Path,
                                                        same_size: bool) -> None:
    """Read in the browser: met green and not met red, the run's own split counts, figures not
    from this run marked (folded away beside a run of another size), long params wrapped, and a
    poses session's absent cameras not listed as a problem."""
    _issue29_fixture(tmp_path, measured_on="{participants: 1, trials: 12}" if same_size
                     else "{participants: 5, trials: 330}")
    _fixture.build(tmp_path)
    s = browser.open((tmp_path / "reports" / "index.html").as_uri())
    got = browser.evaluate(s, ISSUE29_JS)
    assert got["met"] == ["met", "rgb(38, 115, 61)"], got["met"]  # green
    assert got["unmet"] == ["not met", "rgb(170, 51, 51)"], got["unmet"]  # red
    assert "on its 300 train / 30 test trials" in got["caption"]  # the thesis's, said as such
    assert ("This run: seed: 3 train / 1 test trials; lpo: 2 folds of 3–4 train / 1–2 test "
            "trials.") in got["caption"], got["caption"]
    for section in ("latency", "search", "bench"):
        note = got["notes"][section]
        if section == "search":
            continue  # the fixture has no search: the section says so instead
        assert note and note.startswith("Not from this run."), (section, note)
        assert "reports/bench.json" in note and "make bench" in note and "undated" in note
    bench_note = got["notes"]["bench"]
    assert ("the size of this run" in bench_note) == same_size, bench_note
    assert got["benchShown"] == same_size  # another size: folded away behind the note
    if not same_size:
        assert "while this run has 1 participant, 12 trials" in bench_note
    assert got["preRight"] <= got["page"] and got["wide"] <= got["page"], got
    assert got["preHidden"] <= 0, got  # wrapped: nothing behind a scroll bar, nor cut off in print
    browser.call("Emulation.setEmulatedMedia", {"media": "print"}, session=s)
    printed = browser.evaluate(s, ISSUE29_JS)
    assert printed["preRight"] <= printed["page"] and printed["preHidden"] <= 0, printed
    assert got["reach"].count("[no interval: too few test trials]") == 1, got["reach"]
    # the pose heatmap says which poses this run's folds held: 1-2 of the named 1-5
    assert "1,2,3 (data: 1,2)" in got["heat"] and "1,2,3,4,5 (data: 1,2)" in got["heat"]
    assert "1,2 (data" not in got["heat"]  # a setting holding what it names is left as it is
    problems = [r for r in got["problems"] if "roles missing" in r]
    assert problems == ["s01\troles missing\thand_image"], problems  # p01-poses needs no camera
