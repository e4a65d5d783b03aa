"""rps3 report: the page's content (checks read from the committed results, a wrong value
fails its check), the CLI's file safety, and the page in headless Chromium (no console error,
every image decodes, no request leaves the file, prints to PDF)."""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rps3_mj.outputs import report as page

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def rps3(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-c", "import sys; from rps3_mj.cli import main; sys.exit(main())", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        check=False,
    )


@pytest.fixture(scope="module")
def committed() -> page.Report:
    return page.build_report(page.find_sources([DOCS]))


def test_the_committed_results_are_all_found_and_pass(committed) -> None:
    assert committed.missing == ()
    sections = {s.title for s in committed.sections}
    assert {"Analytic model vs MuJoCo", "Bare-scene checks", "Legs with mass"} <= sections
    model = [c for c in committed.checks if c.section == "Analytic model vs MuJoCo"]
    assert len(model) >= 8 and all(c.status == "pass" for c in model), model
    claims = {c.name: c.status for c in committed.checks if c.name.startswith("claim ")}
    assert claims["claim a (paper, mujoco)"] == "holds"
    # every image of the page is inlined
    figs = [f for s in committed.sections for f in s.figures]
    assert len(figs) >= 30 and all(f.uri.startswith("data:image/png;base64,") for f in figs)


def test_a_value_beyond_its_tolerance_fails_its_check(tmp_path) -> None:
    src = tmp_path / "model_vs_mujoco"
    shutil.copytree(DOCS / "model_vs_mujoco", src)
    res = json.loads((src / "results.json").read_text())
    res["dynamics"]["forward"]["max"] = 2e-8  # tolerance 1e-8 (tests/test_model_vs_mujoco.py)
    (src / "results.json").write_text(json.dumps(res))
    rep = page.build_report(page.find_sources([tmp_path]))
    status = {c.name: c.status for c in rep.checks}
    assert status["forward dynamics, max relative error"] == "fail"
    assert status["inverse dynamics, max relative error"] == "pass"
    assert "figures" in rep.missing and "robustness" in rep.missing
    html = page.render_html(rep)
    assert '<td class="bad">fail</td>' in html and "1 fail" in html


def test_cli_writes_once_and_refuses_to_overwrite(tmp_path) -> None:
    src = tmp_path / "in"
    shutil.copytree(DOCS / "leg_mass", src / "leg_mass")
    proc = rps3("report", "--out", "r.html", "--from", str(src), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("wrote r.html (") and len(proc.stdout.splitlines()) == 1
    first = (tmp_path / "r.html").read_bytes()
    assert b"Legs with mass" in first and b"http://" not in first and b"https://" not in first
    for args, needle in (
        (("--out", "r.html", "--from", str(src)), "already exists"),
        (("--out", "r.txt", "--from", str(src)), "ending in .html"),
        (("--out", "x.html", "--from", str(tmp_path / "nope")), "no such folder"),
        (("--out", "y.html", "--from", str(tmp_path / "r.html")), "not a folder"),
        (("--out", "z.html", "--from", str(src / "leg_mass" / "..")), ""),
    ):
        proc = rps3("report", *args, cwd=tmp_path)
        if not needle:
            assert proc.returncode == 0, proc.stderr
            continue
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0], proc.stderr
    assert (tmp_path / "r.html").read_bytes() == first  # not replaced
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = rps3("report", "--out", "e.html", "--from", str(empty), cwd=tmp_path)
    assert proc.returncode == 2 and "no rps3 results" in proc.stderr
    proc = rps3("report", "--out", "r.html", "--from", str(src), "--overwrite", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


# --------------------------------------------------------------------------------------------
# headless Chromium, driven over the DevTools protocol on --remote-debugging-pipe (stdlib only)
# --------------------------------------------------------------------------------------------
class _Pipe:
    """The DevTools protocol over Chromium's fds 3 (commands) / 4 (replies), NUL-framed JSON."""

    def __init__(self, profile: Path) -> None:
        cmd_r, self.cmd_w = os.pipe()
        self.res_r, res_w = os.pipe()

        def child_fds() -> None:  # in the child: the pipe ends at fds 3 and 4
            a = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(res_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=child_fds,
            pass_fds=(3, 4),
        )
        os.close(cmd_r)
        os.close(res_w)
        self.buf = b""
        self.next_id = 0
        self.events: list[dict] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read(120.0)
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise AssertionError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def wait_event(self, method: str, timeout: float) -> dict:
        for e in self.events:
            if e.get("method") == method:
                return e
        end = time.monotonic() + timeout
        while True:
            e = self._read(max(0.1, end - time.monotonic()))
            self.events.append(e)
            if e.get("method") == method:
                return e

    def drain(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if not select.select([self.res_r], [], [], 0.1)[0] and b"\0" not in self.buf:
                continue
            self.events.append(self._read(1.0))

    def _read(self, timeout: float) -> dict:
        end = time.monotonic() + timeout
        while b"\0" not in self.buf:
            left = end - time.monotonic()
            if left <= 0 or not select.select([self.res_r], [], [], left)[0]:
                raise TimeoutError(f"no reply from Chromium in {timeout:.0f} s")
            chunk = os.read(self.res_r, 1 << 20)
            if not chunk:
                raise ConnectionError("Chromium closed the DevTools pipe")
            self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def close(self) -> None:
        with contextlib.suppress(OSError, AssertionError, TimeoutError, ConnectionError):
            self.send("Browser.close")
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self.cmd_w)
        os.close(self.res_r)


@pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium not installed (Debian: apt-get install -y chromium; CI installs it)",
)
def test_page_in_headless_chromium(committed, tmp_path) -> None:
    html = tmp_path / "report.html"
    page.write_report(html, committed)
    url = html.as_uri()
    cdp = _Pipe(tmp_path / "profile")
    try:
        target = cdp.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        sid = cdp.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            cdp.send(f"{domain}.enable", session=sid)
        cdp.send("Page.navigate", {"url": url}, session=sid)
        cdp.wait_event("Page.loadEventFired", timeout=180.0)
        images = cdp.send(
            "Runtime.evaluate",
            {
                "expression": "JSON.stringify(Array.from(document.images).map("
                "i => [i.complete, i.naturalWidth, i.alt]))",
                "returnByValue": True,
            },
            session=sid,
        )["result"]["value"]
        pdf = cdp.send("Page.printToPDF", {"printBackground": True}, session=sid)["data"]
        cdp.drain(1.0)
    finally:
        cdp.close()
    imgs = json.loads(images)
    assert len(imgs) >= 30
    assert all(ok and width > 0 for ok, width, _ in imgs), [a for ok, w, a in imgs if not w]
    events = [e for e in cdp.events if e.get("sessionId") == sid]
    errors = [
        e["params"]
        for e in events
        if e["method"] == "Runtime.exceptionThrown"
        or (e["method"] == "Runtime.consoleAPICalled" and e["params"]["type"] == "error")
        or (e["method"] == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")
    ]
    assert not errors, errors
    requests = [
        e["params"]["request"]["url"] for e in events if e["method"] == "Network.requestWillBeSent"
    ]
    assert url in requests  # the monitor saw the page itself
    outside = [u for u in requests if u != url and not u.startswith("data:")]
    assert not outside, outside
    data = base64.b64decode(pdf)
    assert data.startswith(b"%PDF") and len(data) > 100_000
