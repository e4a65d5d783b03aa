"""``rps3 sweep`` as a new user meets it, run as the real command in a subprocess: a
``--scheduler`` that is not a Dask scheduler, specs that cannot be served (sizes, impossible
distributions, encodings, huge grids), too many workers, a no-op resume, the example's file
name. Each mistake is one line on stderr, exit status 2, and no output folder."""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

TINY = """\
[study]
name = "tiny"
duration = 0.1
samples = 1
"""


def _rps3(*args: str, timeout: float = 300) -> tuple[subprocess.CompletedProcess, float]:
    """``rps3 ARGS`` in a subprocess; (the result, its wall time in s)."""
    t0 = time.monotonic()
    res = subprocess.run(
        [sys.executable, "-c", "import sys; from rps3_mj.cli import main; sys.exit(main())", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    return res, time.monotonic() - t0


def _one_line_error(res: subprocess.CompletedProcess, *needles: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert res.stderr.count("\n") == 1, res.stderr[-2000:]
    assert res.stderr.startswith("rps3 sweep: error:"), res.stderr
    for n in needles:
        assert n in res.stderr, res.stderr


def _spec(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------------------------
# --scheduler: servers on free loopback ports that are not Dask schedulers
# --------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _server(kind: str) -> Iterator[int]:
    """A loopback server on a free port: ``http`` (http.server, as the Dask dashboard is),
    ``silent`` (accepts and never answers) or ``garbage`` (answers bytes that are not Dask's
    protocol at once). Yields the port."""
    if kind == "http":
        from http.server import HTTPServer, SimpleHTTPRequestHandler

        httpd = HTTPServer(("127.0.0.1", 0), SimpleHTTPRequestHandler)
        t = threading.Thread(target=httpd.serve_forever, daemon=True)
        t.start()
        try:
            yield httpd.server_address[1]
        finally:
            httpd.shutdown()
            httpd.server_close()
        return
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    conns: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            conns.append(c)
            if kind == "garbage":
                with contextlib.suppress(OSError):
                    c.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\nnot dask\n" * 8)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        t.join(2)
        for c in conns:
            c.close()
        srv.close()


@pytest.mark.parametrize("kind", ["http", "silent", "garbage"])
def test_a_scheduler_that_is_not_dask_is_one_line_within_30_s(tmp_path, kind):
    # before: an HTTP server hung > 120 s (the handshake has no timeout), one answering
    # garbage died with a 49-line traceback ('Unable to allocate 3.07 EiB')
    pytest.importorskip("distributed")
    spec = _spec(tmp_path, TINY)
    with _server(kind) as port:
        res, wall = _rps3(
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            f"tcp://127.0.0.1:{port}",
            timeout=90,
        )
    _one_line_error(res, f"127.0.0.1:{port}", "not a Dask scheduler")
    # the greeting check gives up after 8 s; 30 s is the promise, with the interpreter's
    # start-up (2-8 s under load) on top
    assert wall < 30.0, wall
    assert not (tmp_path / "o").exists()


def test_a_refused_scheduler_port_is_one_line_at_once(tmp_path):
    pytest.importorskip("distributed")
    spec = _spec(tmp_path, TINY)
    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res, _ = _rps3(
        "sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler", f"127.0.0.1:{port}"
    )
    _one_line_error(res, "cannot connect", "refused")
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# sizes: refused with the numbers, before the folder exists
# --------------------------------------------------------------------------------------------
def test_a_duration_that_cannot_fit_in_memory_is_refused_with_the_numbers(tmp_path):
    # before: the study started and a chunk died with 'MemoryError: Unable to allocate
    # 1.46 TiB', leaving the study folder
    spec = _spec(tmp_path, TINY.replace("duration = 0.1", "duration = 1e9"))
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1")
    _one_line_error(res, "1,000,000,000,001 samples", "memory", "--max-memory", "study.duration")
    assert re.search(r"needs about [\d.]+ [TPE]B", res.stderr), res.stderr
    assert not (tmp_path / "o").exists()


def test_max_memory_is_the_limit_of_a_sweep_too(tmp_path):
    # 10 s runs: 10,001 samples; one chunk of 1 run needs ~9 MB (memory_needed), so a
    # 1 MB limit refuses it and names the limit
    spec = _spec(tmp_path, TINY.replace("duration = 0.1", "duration = 10.0"))
    res, _ = _rps3(
        "sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1", "--max-memory", "0.001"
    )
    _one_line_error(res, "the limit is 1 MB", "10,001 samples")
    assert not (tmp_path / "o").exists()


def test_a_run_count_whose_rows_cannot_be_held_is_refused(tmp_path):
    # before: 2e12 runs started a study (folder created, chunk bookkeeping over 8e10 chunks)
    spec = _spec(tmp_path, TINY.replace("samples = 1", "samples = 1000000000000"))
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"), timeout=120)
    _one_line_error(res, "2,000,000,000,000 runs", "memory")
    assert not (tmp_path / "o").exists()


def test_a_huge_grid_is_refused_before_it_is_built(tmp_path):
    # 20^4 = 160,000 valid points: before, each was parsed (~1.5 ms, minutes in all) first
    values = "[" + ", ".join(f"{1 + k}.0" for k in range(20)) + "]"
    grid = "\n".join(
        f'"{key}" = {values}'
        for key in ("gains.fl.omega", "mismatch.scale", "initial_offset.Zc", "disturbance.onset")
    )
    spec = _spec(tmp_path, TINY + "\n[grid]\n" + grid)
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"), timeout=120)
    _one_line_error(res, "160,000 grid points", "20 x 20 x 20 x 20")
    assert not (tmp_path / "o").exists()


def test_too_many_workers_are_capped_with_a_notice(tmp_path):
    # before: --workers 1000 started one process per chunk (48 here), no word said
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    spec = _spec(tmp_path, TINY.replace("samples = 1", "samples = 3"))
    res, _ = _rps3(
        "sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1000", "--no-figures"
    )
    assert res.returncode == 0, res.stderr[-2000:]
    notice = [ln for ln in res.stderr.splitlines() if "capped" in ln]
    assert len(notice) == 1, res.stderr
    assert f"--workers 1000 capped to {cores}" in notice[0] and "--oversubscribe" in notice[0]
    assert "6 runs" in res.stdout


# --------------------------------------------------------------------------------------------
# specs a new user writes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ('m_p = { dist = "uniform", low = -60.0, high = -40.0 }', "plant.m_p"),
        ('m_p = { dist = "normal", mean = -50.0, std = 1.0 }', "plant.m_p"),
        ("Ixx = -1.0", "plant.Ixx"),
        ('Izz = { dist = "uniform", low = -0.1, high = 2.0 }', "plant.Izz"),
    ],
)
def test_a_plant_distribution_outside_the_physical_domain_is_refused(tmp_path, table, needle):
    # before: accepted; every run 'infeasible' and matplotlib UserWarnings on stderr
    spec = _spec(tmp_path, TINY + "\n[plant]\n" + table + "\n")
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"))
    _one_line_error(res, needle, "<= 0")
    assert not (tmp_path / "o").exists()


def test_every_run_infeasible_says_why_without_warnings(tmp_path):
    # a start below the base (x0 outside the workspace) for every draw: the study runs (the
    # workspace is the plant's business), says why in one line, and no UserWarning leaks
    spec = _spec(tmp_path, TINY + "\n[initial_offset]\nZc = -1.0\n")
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Warning" not in res.stderr, res.stderr
    assert "every run was infeasible" in res.stdout and "Zc" in res.stdout


def test_a_spec_that_is_not_utf8_names_the_file(tmp_path):
    spec = tmp_path / "latin1.toml"
    spec.write_bytes('[study]\nname = "caf\u00e9"\n'.encode("latin-1"))
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"))
    _one_line_error(res, str(spec), "UTF-8", "0xe9")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("what", ["missing", "folder"])
def test_an_unreadable_spec_names_the_file(tmp_path, what):
    spec = tmp_path / "spec.toml"
    if what == "folder":
        spec.mkdir()
    res, _ = _rps3("sweep", str(spec), "--out", str(tmp_path / "o"))
    _one_line_error(res, f"{spec}: cannot read the spec")
    assert not (tmp_path / "o").exists()


def test_out_that_is_a_file_is_refused_before_the_spec_is_run(tmp_path):
    spec = _spec(tmp_path, TINY)
    blocker = tmp_path / "o"
    blocker.write_text("mine\n")
    res, _ = _rps3("sweep", str(spec), "--out", str(blocker))
    _one_line_error(res, str(blocker), "not a folder")
    assert blocker.read_text() == "mine\n"


# --------------------------------------------------------------------------------------------
# resume, example, help
# --------------------------------------------------------------------------------------------
def _wall(report: Path) -> float:
    m = re.search(r"Wall time ([\d.]+) s", report.read_text(encoding="utf-8"))
    assert m, report.read_text(encoding="utf-8")[:500]
    return float(m.group(1))


def test_a_no_op_resume_keeps_the_reports_wall_time(tmp_path):
    # before: the second (no-op) run rewrote report.md with 'Wall time 0.0 s'
    spec = _spec(tmp_path, TINY)
    out = tmp_path / "o"
    args = ("sweep", str(spec), "--out", str(out), "--workers", "1", "--no-figures")
    res, _ = _rps3(*args)
    assert res.returncode == 0, res.stderr[-2000:]
    first = _wall(out / "report.md")
    assert first > 0.0
    res, _ = _rps3(*args)
    assert res.returncode == 0 and "(2 already done, 0 run now" in res.stdout
    assert _wall(out / "report.md") == first


def test_the_example_comment_and_the_readme_name_the_same_file():
    res, _ = _rps3("sweep", "--example")
    assert res.returncode == 0
    run_line = re.search(r"#\s+rps3 sweep (\S+\.toml) --out", res.stdout)
    assert run_line, res.stdout[:800]
    name = run_line.group(1)
    for doc in (ROOT / "README.md", ROOT / "docs" / "robustness" / "README.md"):
        text = doc.read_text(encoding="utf-8")
        assert f"rps3 sweep --example > {name}" in text, (doc, name)


@pytest.mark.parametrize("command", ["", "simulate", "render", "view", "sweep"])
def test_help_speaks_of_the_project_not_of_issues(command):
    res, _ = _rps3(*([command] if command else []), "--help")
    assert res.returncode == 0
    assert not re.search(r"issue \d", res.stdout, re.IGNORECASE), res.stdout


@pytest.mark.parametrize("script", ["robustness.py", "leg_mass_study.py"])
def test_validate_scripts_help_speaks_of_the_project_not_of_issues(script):
    res = subprocess.run(
        [sys.executable, str(ROOT / "validate" / script), "--help"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert not re.search(r"issue \d", res.stdout, re.IGNORECASE), res.stdout
