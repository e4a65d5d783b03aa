"""The real ``rps3`` entry point in a subprocess: no lost files, interrupts, one-line errors.

Every test runs the installed console script (``rps3`` next to this Python), as a user would,
and opens every file left behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_render import needs_gl

from rps3_mj.cli.simulate import PLOT_NAMES
from rps3_mj.files import TEMP_MARK
from rps3_mj.sim.results import CSV_COLUMNS, Result

RPS3 = Path(sys.executable).with_name("rps3")
pytestmark = pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")


def rps3(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run(
        [str(RPS3), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit status 2, no traceback, stderr is ONE line (the message) and holds needles."""
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    last = lines[0]
    for n in needles:
        assert n in last, last
    return last


def no_temp_files(folder: Path) -> None:
    left = [p.name for p in folder.rglob("*") if TEMP_MARK in p.name]
    assert not left, left


def open_everything(folder: Path) -> list[str]:
    """Open every file under ``folder`` with a reader of its type; return the names."""
    import imageio.v3 as iio

    names = []
    for p in sorted(folder.iterdir()):
        if p.suffix == ".npz":
            assert len(Result.load(p)) > 1
        elif p.suffix == ".csv":
            data = np.loadtxt(p, delimiter=",", skiprows=1)  # the header, then the rows
            assert data.shape[1] == len(CSV_COLUMNS)
        elif p.suffix == ".json":  # the CSV's metadata sidecar, the same as the npz's
            assert json.loads(p.read_text()) == Result.load(p.with_suffix(".npz")).metadata
        elif p.suffix == ".png":
            assert iio.imread(p).ndim == 3
        elif p.suffix == ".mp4":
            assert iio.imread(p).ndim == 4
        else:
            raise AssertionError(f"unexpected file {p.name}")
        names.append(p.name)
    return names


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A short saved SMC result (0.3 s, analytic plant)."""
    d = tmp_path_factory.mktemp("good")
    proc = rps3(
        "simulate",
        "--plant",
        "analytic",
        "--controller",
        "smc",
        "--duration",
        "0.3",
        "--out",
        str(d),
        "--no-progress",
        cwd=d,
    )
    assert proc.returncode == 0, proc.stderr
    return d / "nominal_smc_analytic_300ms.npz"


# ---------------------------------------------------------------------------------------------
# data safety


@needs_gl
def test_render_never_touches_a_file_it_did_not_create(good, tmp_path) -> None:
    for name in ("fl.npz", "notes.txt", "old.mp4"):
        victim = tmp_path / name
        victim.write_text("precious")
        proc = rps3(
            "render", str(good), "--out", name, "--size", "64x48", "--no-progress", cwd=tmp_path
        )
        why = "must end in .mp4" if name != "old.mp4" else "already exists"
        assert_one_line_error(proc, name, why)
        assert victim.read_text() == "precious"
    # asked for: replaced by a complete video
    proc = rps3(
        "render",
        str(good),
        "--out",
        "old.mp4",
        "--size",
        "64x48",
        "--fps",
        "10",
        "--overwrite",
        "--no-progress",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "old.mp4").read_bytes() != b"precious"
    no_temp_files(tmp_path)


def test_simulate_refuses_to_replace_and_names_configurations_apart(tmp_path) -> None:
    out = tmp_path / "out"
    args = (
        "simulate",
        "--plant",
        "analytic",
        "--controller",
        "fl",
        "--duration",
        "0.1",
        "--out",
        str(out),
        "--no-progress",
    )
    assert rps3(*args, cwd=tmp_path).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    again = rps3(*args, cwd=tmp_path)
    assert_one_line_error(again, "already exist", "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # refused before running
    # other configurations into the same folder get their own names
    other = rps3(
        "simulate",
        "--plant",
        "analytic",
        "--controller",
        "fl",
        "--duration",
        "0.2",
        "--sensor",
        "encoders",
        "--out",
        str(out),
        "--no-progress",
        cwd=tmp_path,
    )
    assert other.returncode == 0, other.stderr
    for name, data in before.items():
        assert (out / name).read_bytes() == data, name
    # --sensor encoders on the analytic plant is honoured (not silently ignored)
    assert (
        Result.load(out / "nominal_fl_analytic_encoders_200ms.npz").metadata["sensor"] == "encoders"
    )
    assert rps3(*args, "--overwrite", cwd=tmp_path).returncode == 0
    open_everything(out)
    no_temp_files(out)


def _interrupt_when(
    cmd: list[str], cwd: Path, ready: callable, sig: int, timeout: float = 300
) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen(
        [str(RPS3), *cmd],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    t0 = time.monotonic()
    while not ready() and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.05)
    assert proc.poll() is None, f"finished before the interrupt: {proc.communicate()}"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _temp_exists(folder: Path, suffix: str) -> bool:
    return folder.is_dir() and any(
        TEMP_MARK in p.name and p.suffix == suffix for p in folder.iterdir()
    )


def _existed_for(path: Path, seconds: float) -> bool:
    try:
        return time.time() - path.stat().st_mtime > seconds
    except FileNotFoundError:
        return False


def _one_line_interrupt(proc: subprocess.CompletedProcess, sig: int, status: int) -> str:
    assert proc.returncode == status, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert f"interrupted by {signal.Signals(sig).name}" in lines[0]
    return lines[0]


def test_sigterm_during_the_simulation_leaves_nothing(tmp_path) -> None:
    sig, status = signal.SIGTERM, 143
    out = tmp_path / "out"
    # encoders: the general numpy loop, seconds long (the compiled pose-sensor loop finishes
    # these 2 x 20 s in a fraction of a second, before the interrupt could arrive)
    proc = _interrupt_when(
        [
            "simulate",
            "--plant",
            "analytic",
            "--sensor",
            "encoders",
            "--duration",
            "20",
            "--out",
            str(out),
            "--no-progress",
        ],
        tmp_path,
        lambda: _existed_for(out, 1.0),
        sig,
    )  # made once all checks passed
    line = _one_line_interrupt(proc, sig, status)
    assert "simulating SMC and FL" in line and "no file was written" in line
    assert list(out.iterdir()) == []


@needs_gl
def test_sigint_during_the_video_keeps_the_finished_results_and_plots(tmp_path) -> None:
    sig, status = signal.SIGINT, 130
    out = tmp_path / "out"
    proc = _interrupt_when(
        [
            "simulate",
            "--plant",
            "analytic",
            "--duration",
            "2",
            "--video",
            "--size",
            "64x48",
            "--fps",
            "1500",
            "--out",
            str(out),
            "--no-progress",
        ],
        tmp_path,
        lambda: _temp_exists(out, ".mp4"),
        sig,
    )
    line = _one_line_interrupt(proc, sig, status)
    assert "while rendering the video" in line and "kept 10 complete file(s)" in line
    # the finished runs and plots are complete and valid; no video, no temporary file
    names = open_everything(out)
    assert names == sorted(
        [f"nominal_{k}_analytic_2s.{e}" for k in ("fl", "smc") for e in ("csv", "json", "npz")]
        + [f"nominal_analytic_2s_{n}.png" for n in PLOT_NAMES]
    )
    assert len(Result.load(out / "nominal_smc_analytic_2s.npz")) == 2001
    no_temp_files(out)


@needs_gl
def test_interrupted_render_leaves_no_video(good, tmp_path) -> None:
    video = tmp_path / "v.mp4"
    proc = _interrupt_when(
        [
            "render",
            str(good),
            "--out",
            str(video),
            "--size",
            "64x48",
            "--fps",
            "3000",
            "--no-progress",
        ],
        tmp_path,
        lambda: any(TEMP_MARK in p.name for p in tmp_path.iterdir()),
        signal.SIGINT,
    )
    assert proc.returncode == 130, proc.stderr
    assert "interrupted by SIGINT while rendering" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []  # no v.mp4, no temporary file


# ---------------------------------------------------------------------------------------------
# one-line errors


def test_render_bad_inputs_say_which_file_and_what(good, tmp_path) -> None:
    import zipfile

    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "trunc.npz").write_bytes(good.read_bytes()[:2000])
    (tmp_path / "text.npz").write_text("hello")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with zipfile.ZipFile(good) as z, zipfile.ZipFile(tmp_path / "partial.npz", "w") as w:
        for item in z.infolist():
            if item.filename != "F.npy":
                w.writestr(item, z.read(item))
    (tmp_path / "adir").mkdir()
    csv = good.with_suffix(".csv")
    cases = {
        "empty.npz": "empty file",
        "trunc.npz": "not an rps3 result",
        "text.npz": "not an rps3 result",
        "foreign.npz": "missing field(s) t, x,",
        "partial.npz": "missing field(s) F",
        "adir": "is a directory",
        str(csv): "CSV",
        "nope.npz": "no such file",
    }
    for name, why in cases.items():
        proc = rps3("render", name, "--out", "v.mp4", "--no-progress", cwd=tmp_path)
        assert_one_line_error(proc, name, why)
    assert not (tmp_path / "v.mp4").exists()


def test_usage_mistakes_are_one_line_naming_the_option(tmp_path) -> None:
    # argparse's own errors (unknown option, bad value, missing argument): one line, no usage
    # block above it, and where to look
    cases = {
        ("simulate", "--bogus"): "unrecognized arguments: --bogus",
        ("simulate", "--duration", "-1"): "argument --duration",
        ("simulate", "--scenario", "nope"): "unknown scenario 'nope'",
        ("render",): "the following arguments are required",
        (): "COMMAND",
    }
    for args, why in cases.items():
        line = assert_one_line_error(rps3(*args, cwd=tmp_path), why)
        assert "--help" in line, line
        assert not line.startswith("usage:"), line


def test_requests_too_large_are_refused_with_the_numbers(good, tmp_path) -> None:
    big = rps3("simulate", "--plant", "analytic", "--duration", "1e9", "--out", "o", cwd=tmp_path)
    assert_one_line_error(big, "needs about 1.22 PB", "--max-memory")
    big = rps3("simulate", "--plant", "analytic", "--duration", "1e6", "--out", "o", cwd=tmp_path)
    assert_one_line_error(big, "needs about", "1,000,000,001 samples")
    # the limit is the user's to change: a tiny one refuses even a short run
    small = rps3(
        "simulate",
        "--plant",
        "analytic",
        "--duration",
        "0.1",
        "--max-memory",
        "1e-6",
        "--out",
        "o",
        cwd=tmp_path,
    )
    assert_one_line_error(small, "limit is 1 kB")
    frames = rps3("render", str(good), "--out", "v.mp4", "--fps", "1000000", cwd=tmp_path)
    assert_one_line_error(frames, "300,001 frames", "--max-frames")
    assert not (tmp_path / "o").exists() and not (tmp_path / "v.mp4").exists()


def test_every_option_is_checked_before_simulating(tmp_path) -> None:
    base = (
        "simulate",
        "--plant",
        "analytic",
        "--duration",
        "0.1",
        "--video",
        "--out",
        "o",
        "--no-progress",
    )
    assert_one_line_error(
        rps3(*base, "--camera", "top", cwd=tmp_path), "camera 'top'", "iso, side, track"
    )
    assert_one_line_error(rps3(*base, "--fps", "0", cwd=tmp_path), "--fps", "> 0")
    assert_one_line_error(rps3(*base, "--size", "641x360", cwd=tmp_path), "must be", "even")
    assert_one_line_error(rps3(*base, "--fps", "1e7", cwd=tmp_path), "frames", "--max-frames")
    assert not (tmp_path / "o").exists()  # nothing was simulated or written


@needs_gl
def test_a_frame_larger_than_the_offscreen_buffer_is_named_as_such(good, tmp_path) -> None:
    for args in (
        ("simulate", "--plant", "analytic", "--duration", "0.1", "--video", "--out", "o"),
        ("render", str(good), "--out", "v.mp4"),
    ):
        proc = rps3(*args, "--size", "100000x100000", "--no-progress", cwd=tmp_path)
        assert_one_line_error(proc, "100000x100000 exceeds the offscreen buffer")
        assert "Install" not in proc.stderr  # not blamed on a missing OpenGL
    assert list(tmp_path.iterdir()) == []
