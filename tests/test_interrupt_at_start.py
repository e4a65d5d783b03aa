"""An interrupt in the first instants of ``rps3`` (issue 17): the console script installs its
signal handlers before anything heavy loads, so SIGINT / SIGTERM while numpy, numba or MuJoCo
are being loaded is exit 130 / 143 and one line, never a ``KeyboardInterrupt`` traceback or a
silent death by the signal (the old code: ``import rps3_mj`` loaded numpy and the model before
``rps3_mj.cli.main`` could catch anything).

The instants are defined by the process's state (a shared library appearing in
``/proc/<pid>/maps``), not by wall time: on a loaded machine Python's own start (``site``,
before the console script's first line, which no project code can cover) takes from 0.05 s to
well over 0.2 s, so a fixed delay after the spawn would hit Python's start on one machine and
the simulation on another."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rps3_mj import public

RPS3 = Path(sys.executable).with_name("rps3")
ROOT = Path(__file__).resolve().parents[1]


def _mapped(pid: int, needle: str) -> bool:
    try:
        with open(f"/proc/{pid}/maps", encoding="ascii", errors="replace") as fh:
            return needle in fh.read()
    except OSError:
        return False


@pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    ("sig", "library", "delay"),
    [
        # numpy's core extension mapped: the first heavy module is loading
        (signal.SIGINT, "_multiarray_umath", 0.0),
        (signal.SIGTERM, "_multiarray_umath", 0.0),
        (signal.SIGINT, "_multiarray_umath", 0.05),
        (signal.SIGTERM, "_multiarray_umath", 0.1),
        # numba's LLVM mapped: numba (and its many modules) loading
        (signal.SIGINT, "libllvmlite", 0.0),
        (signal.SIGTERM, "libllvmlite", 0.2),
    ],
)
def test_an_interrupt_while_the_first_modules_load(tmp_path, sig, library, delay) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [str(RPS3), "simulate", "--duration", "5", "--out", str(out), "--no-progress"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )
    t0 = time.monotonic()
    while proc.poll() is None and not _mapped(proc.pid, library) and time.monotonic() - t0 < 120:
        time.sleep(0.002)  # poll fast: numpy's import takes ~0.1 s from the mapping on
    assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + int(sig), err  # not -2 / -15 (killed) nor 1
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rps3 simulate: interrupted by {signal.Signals(sig).name} while")
    assert "no file was written" in lines[0], lines[0]
    assert not out.exists() or not any(out.iterdir())


def test_the_console_script_loads_nothing_heavy_before_its_handlers() -> None:
    """What ``rps3`` imports before :func:`rps3_mj.cli.main` catches signals: the package root,
    ``rps3_mj.cli`` and ``rps3_mj.cli.session`` load no rps3_mj module beyond them and none of
    numpy, numba, mujoco (the old root imported the model, hence numpy, at once)."""
    code = (
        "import sys; import rps3_mj.cli, rps3_mj.cli.session; "
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rps3_mj', 'numpy', 'numba', 'mujoco', 'argparse'))))"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    loaded = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env
    ).stdout.split()
    assert loaded == ["rps3_mj", "rps3_mj.cli", "rps3_mj.cli.session"]


def test_the_root_names_are_the_table_and_load_when_first_used() -> None:
    """``rps3_mj``'s lazy names are exactly :data:`rps3_mj.public.ROOT_SOURCES`, each the object
    of its module, and the type checkers' imports in ``rps3_mj/__init__.py`` name the same."""
    import importlib

    import rps3_mj

    assert set(public.ROOT) | {"dynamics", "kinematics"} == set(public.ROOT_SOURCES)
    for name, source in public.ROOT_SOURCES.items():
        module = importlib.import_module(source)
        expected = module if source == f"rps3_mj.{name}" else getattr(module, name)
        assert getattr(rps3_mj, name) is expected, name
        assert name in dir(rps3_mj)
    with pytest.raises(AttributeError, match="has no attribute 'kinematic'"):
        rps3_mj.kinematic  # a misspelling is still an AttributeError
    tree = ast.parse((ROOT / "rps3_mj" / "__init__.py").read_text(encoding="utf-8"))
    typed = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom)
                for a in imp.names:
                    typed[a.name] = (
                        f"{imp.module}.{a.name}" if imp.module == "rps3_mj" else imp.module
                    )
    assert typed == public.ROOT_SOURCES


_NOTICE = """
import os, sys
from rps3_mj.cli import main

class Stop(BaseException):
    pass

class Err:
    def write(self, text):
        if "first run" in text:
            heavy = ("scipy.signal", "scipy.stats", "matplotlib")
            print(" ".join(m for m in heavy if m in sys.modules) or "none")
            raise Stop
    def flush(self):
        pass
    def isatty(self):
        return False

sys.stderr = Err()
try:
    main(["simulate", "--out", os.path.join(sys.argv[1], "out")])
except Stop:
    pass
"""


def test_the_first_run_notice_comes_before_the_slow_imports(tmp_path) -> None:
    """The notice is printed before scipy.signal (1-5 s to import on the 2 busy cores; the old
    code imported it with rps3_mj.sim.results: the notice came 9-15 s after the start at load
    6-7 instead of ~2.5 s), scipy.stats or matplotlib are loaded."""
    (tmp_path / "notice.py").write_text(_NOTICE)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "notice.py", str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.stdout.split() == ["none"], (proc.stdout, proc.stderr)
