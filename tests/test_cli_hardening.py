"""The real ``rps3 simulate`` in a subprocess, as a new user meets it (issue 17): interrupts at
any moment, what an interrupted or failed command says it kept (compared with the disk), a
full disk, the first run's compile notice, and the small mistakes (option case, odd
durations, ``--out`` under a file, a misspelt scenario).

Every test runs the console script next to this Python and checks the exit status and the ONE
line on stderr."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rps3_mj.cli.simulate import FIRST_RUN_NOTICE
from rps3_mj.files import TEMP_MARK

RPS3 = Path(sys.executable).with_name("rps3")
pytestmark = pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")

#: A short run: the analytic plant, 0.2 s of the nominal scenario (a fraction of a second warm).
SHORT = ("--plant", "analytic", "--duration", "0.2")


def _env(**extra: str) -> dict[str, str]:
    return dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **extra)


def rps3(*args: str, cwd: Path, timeout: float = 600, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(RPS3), *args],
        check=False,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_env(**env),
    )


def one_line(proc: subprocess.CompletedProcess, status: int) -> str:
    """Exit ``status``, no traceback, exactly one line on stderr (besides the first run's
    compile notice): that line."""
    assert proc.returncode == status, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln != FIRST_RUN_NOTICE]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def kept_names(line: str) -> set[str]:
    """The file names a 'kept N complete file(s) in DIR: a, b' clause lists (empty set for
    'no file was written')."""
    m = re.search(r"kept (\d+) complete file\(s\) in [^:]+: (.*?)(?:;| \(complete|$)", line)
    if m is None:
        assert "no file was written" in line, line
        return set()
    names = {n.strip() for n in m.group(2).split(",")}
    assert len(names) == int(m.group(1)), line
    return names


def no_temp_files(folder: Path) -> None:
    if folder.is_dir():
        left = [p.name for p in folder.iterdir() if TEMP_MARK in p.name]
        assert not left, left


def _maps(pid: int, needle: str) -> bool:
    try:
        with open(f"/proc/{pid}/maps", encoding="ascii", errors="replace") as fh:
            return needle in fh.read()
    except OSError:
        return False


def _signal_when(args, cwd, ready, sig, delay=0.0, timeout=600, **env):
    proc = subprocess.Popen(
        [str(RPS3), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(**env),
    )
    t0 = time.monotonic()
    while proc.poll() is None and not ready(proc) and time.monotonic() - t0 < timeout:
        time.sleep(0.01)
    assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
    time.sleep(delay)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# ---------------------------------------------------------------------------------------------
# interrupts


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    ("sig", "delay"),
    [(signal.SIGINT, 0.0), (signal.SIGINT, 0.3), (signal.SIGTERM, 0.0), (signal.SIGTERM, 0.6)],
)
def test_an_interrupt_while_the_modules_load_is_an_interrupt(tmp_path, sig, delay) -> None:
    """The signal arrives while MuJoCo's library is being loaded (the moment it is mapped, and
    shortly after): exit 130 / 143 and one line, not "install libegl1" (the old code, exit 1:
    the interrupt inside the extension's import surfaced as an ImportError, reported as a
    missing OpenGL) and not a traceback."""
    out = tmp_path / "out"
    # the MuJoCo plant (an analytic run never loads libmujoco) and a run long enough that no
    # file is complete 0.6 s after the library is mapped (5 s of MuJoCo: ~2 s warm on 2 cores)
    proc = _signal_when(
        ["simulate", "--plant", "mujoco", "--duration", "5", "--out", str(out), "--no-progress"],
        tmp_path,
        lambda p: _maps(p.pid, "libmujoco"),
        sig,
        delay,
    )
    line = one_line(proc, 128 + int(sig))
    assert f"interrupted by {signal.Signals(sig).name}" in line, line
    assert "libegl1" not in line and "OpenGL" not in line, line
    assert kept_names(line) == set()
    no_temp_files(out)


def test_an_interrupt_while_writing_lists_exactly_what_is_on_disk(tmp_path) -> None:
    """SIGINT while the CSV is written (its temporary file exists, so the npz before it is
    complete): the line lists the complete files, and they are exactly the folder's content
    (the old code said "no file was completed" with a complete npz in the folder)."""
    out = tmp_path / "out"
    proc = _signal_when(
        [
            *("simulate", "--plant", "analytic", "--controller", "smc", "--duration", "30"),
            *("--out", str(out), "--no-progress"),
        ],
        tmp_path,
        lambda p: (
            out.is_dir() and any(TEMP_MARK in n and n.endswith(".csv") for n in os.listdir(out))
        ),
        signal.SIGINT,
    )
    line = one_line(proc, 130)
    assert "interrupted by SIGINT while writing" in line, line
    no_temp_files(out)
    on_disk = set(os.listdir(out))
    assert "nominal_smc_analytic_30s.npz" in on_disk
    assert kept_names(line) == on_disk, (line, on_disk)


@pytest.mark.skipif(os.geteuid() != 0 or sys.platform != "linux", reason="mounts a tmpfs (root)")
def test_a_full_disk_names_the_file_and_what_was_kept(tmp_path) -> None:
    """A 700 kB file system: the npz (~0.4 MB) fits, the CSV does not. One line naming the
    file that did not fit and every complete file kept (= the folder's content), with how to
    replace them (the old code: '[Errno 28] No space left on device', no file named, and the
    npz kept silently so that the re-run was refused as 'already exists')."""
    small = tmp_path / "small"
    small.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=700k", "tmpfs", str(small)]
    if subprocess.run(mount, check=False, capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        out = small / "out"
        args = ["simulate", "--plant", "analytic", "--controller", "smc", "--duration", "2"]
        proc = rps3(*args, "--out", str(out), "--no-progress", cwd=tmp_path)
        line = one_line(proc, 2)
        assert "No space left on device" in line, line
        assert re.search(r"writing \S*nominal_smc_analytic_2s\.\w+", line), line
        no_temp_files(out)
        assert kept_names(line) == set(os.listdir(out)), line
        assert "--overwrite replaces them" in line, line
    finally:
        subprocess.run(["umount", str(small)], check=False)


def test_first_run_says_it_compiles_and_an_interrupt_then_is_one_line(tmp_path) -> None:
    """An empty numba cache: the first line on stderr says that kernels are being compiled
    (the old code printed nothing for tens of seconds); SIGTERM one second after it, while
    compiling: exit 143, one line saying so."""
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    out = tmp_path / "out"
    seen: list[str] = []

    def notice(p: subprocess.Popen) -> bool:
        # the notice is the first thing on stderr; read it without blocking past it
        if not seen:
            seen.append(p.stderr.readline().rstrip("\n"))
        return True

    t0 = time.monotonic()
    proc = _signal_when(
        ["simulate", "--out", str(out)],
        tmp_path,
        notice,
        signal.SIGTERM,
        1.0,
        NUMBA_CACHE_DIR=str(cache),
    )
    assert seen == [FIRST_RUN_NOTICE], (seen, proc.stderr)
    line = one_line(proc, 143)
    assert "interrupted by SIGTERM while compiling the numerical kernels" in line, line
    assert time.monotonic() - t0 < 600
    no_temp_files(out)


def test_no_compile_notice_once_cached(tmp_path) -> None:
    """The second of two runs (the first filled numba's cache) prints nothing on stderr."""
    for k in range(2):
        proc = rps3("simulate", *SHORT, "--out", str(tmp_path / f"o{k}"), cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr


# ---------------------------------------------------------------------------------------------
# small mistakes: one line, exit 2, naming the option


def test_choices_are_case_insensitive_like_scenarios(tmp_path) -> None:
    """One rule for every option with fixed choices (the old code took --scenario Nominal but
    refused --controller SMC)."""
    proc = rps3(
        "simulate",
        *SHORT,
        "--scenario",
        "Nominal",
        "--controller",
        "SMC",
        "--sensor",
        "Pose",
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "nominal_smc_analytic_200ms.npz").exists()


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--scenario", "nomnal"], ["unknown scenario 'nomnal'", "did you mean 'nominal'?"]),
        (["--duration", "0.0005"], ["--duration 0.0005 s", "control period", "try 0.001"]),
        (["--duration", "0.0015"], ["--duration 0.0015 s", "try 0.002"]),
        (["--duration", "1e300"], ["--duration 1e+300 s", "--max-memory"]),
        (["--out", "FILE/sub"], ["--out", "FILE is a file"]),
    ],
)
def test_odd_values_are_one_line_naming_the_option(tmp_path, args, needles) -> None:
    (tmp_path / "FILE").write_text("not a folder\n")
    args = [str(tmp_path / a) if a.startswith("FILE") else a for a in args]
    proc = rps3("simulate", "--plant", "analytic", *args, "--no-progress", cwd=tmp_path)
    line = one_line(proc, 2)
    needles = [n.replace("FILE", str(tmp_path / "FILE")) for n in needles]
    for n in needles:
        assert n in line, line
    assert len(line) < 400, line  # no 300-digit sample count
    assert not (tmp_path / "rps3_out").exists()


# ---------------------------------------------------------------------------------------------
# words and numbers


def test_x0_outside_the_workspace_is_said_in_words() -> None:
    """``simulate(x0=[0, 0, -0.5])``: the message says that x0 is outside the workspace (the
    old one: 'reference infeasible at extra state 0 ... at batch index [21]')."""
    from rps3_mj import WorkspaceError
    from rps3_mj.sim.loop import simulate
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    with pytest.raises(WorkspaceError) as info:
        simulate(
            sc.controller("smc"),
            sc.reference,
            x0=[0.0, 0.0, -0.5],
            duration=0.1,
            plant_params=sc.plant_params,
            plant="analytic",
        )
    text = str(info.value)
    assert text.startswith("the initial state x0 = [0.0, 0.0, -0.5]"), text
    assert "outside the workspace" in text and "Zc = -0.5 m" in text, text
    assert "extra state" not in text and "batch index" not in text, text


def test_the_view_line_carries_three_significant_figures() -> None:
    """``rps3 view``'s closing line (the viewer needs a display, so its line builder is
    tested): a 2.32e-04 mrad peak error reads 0.000232, not 0.00 (the old format)."""
    from types import SimpleNamespace

    from rps3_mj.cli.view import summary_line

    stats = SimpleNamespace(
        sim_time=10.0, wall_time=10.04, max_loop_gap=3.2e-9, max_abs_error=(2.32e-7, 3.3e-7, 1e-3)
    )
    line = summary_line("nominal", "smc", stats, 10.0)
    assert "0.000232 mrad, 0.000330 mrad, 1.00 mm" in line, line
    assert "10.0 s simulated in 10.0 s" in line and "3.20e-09 m" in line, line
    assert not re.search(r"\b0\.00(?!\d)", line), line


def test_an_interrupt_inside_a_c_callback_is_raised_again_without_a_traceback(capfd) -> None:
    """A signal whose handler runs inside a C library's callback into Python (llvmlite's object
    cache calls back while numba compiles, on a first run) cannot propagate there: Python prints
    "Exception ignored on calling ctypes callback function" with a traceback and drops it. The
    CLI's signal handling raises it again once the callback returned, and prints nothing."""
    import ctypes
    import time

    from rps3_mj.cli.session import Interrupted, catch_signals

    def body() -> None:
        os.kill(os.getpid(), signal.SIGINT)  # the handler runs inside the callback
        time.sleep(0.05)

    callback = ctypes.CFUNCTYPE(None)(body)
    with pytest.raises(Interrupted), catch_signals() as fired:
        callback()  # called through C: the Interrupted raised in body is dropped there
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # raised again here
            time.sleep(0.01)
    assert fired == [signal.SIGINT]
    assert "Traceback" not in capfd.readouterr().err
