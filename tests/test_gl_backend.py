"""The OpenGL backend (rps3_mj.outputs.gl_backend), through the real ``rps3`` in a subprocess.

A bad backend never takes the process down and is one line naming it and the fix (exit 2); a
command that renders nothing never needs OpenGL, whatever MUJOCO_GL says; with MUJOCO_GL unset
a render gets a headless context. Issue 17; each CLI case failed on dfda6ed (SIGABRT, exit 134,
for glfw without a display; a 24-line traceback for MUJOCO_GL=bogus; the ``Exception ignored in
GLContext.__del__`` traceback for osmesa without libOSMesa).
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_cli_safety import RPS3, assert_one_line_error
from test_render import needs_gl

from rps3_mj.sim.results import ARRAY_FIELDS, Result

pytestmark = pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")


def run(
    *args: str, cwd: Path, timeout: float = 600, **env: str | None
) -> subprocess.CompletedProcess:
    """``rps3 *args`` with the environment changed by ``env`` (None: unset), headless."""
    e = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    for k, v in env.items():
        if v is None:
            e.pop(k, None)
        else:
            e[k] = v
    return subprocess.run(
        [str(RPS3), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=e,
        check=False,
    )


@pytest.fixture(scope="module")
def result_file(tmp_path_factory) -> Path:
    """A short saved result (0.5 s, 16 samples) to render."""
    folder = tmp_path_factory.mktemp("gl")
    n = 16
    t = np.linspace(0.0, 0.5, n)
    x = np.column_stack([0.02 * np.sin(t), np.zeros(n), 0.5 + 0.01 * t])
    arrays = {k: np.full((n, w) if w > 1 else (n,), np.nan) for k, w in ARRAY_FIELDS.items()}
    arrays.update(t=t, x=x, x_ref=x, e=np.zeros((n, 3)), F=np.full((n, 3), 170.0))
    Result(metadata={"controller": "smc", "scenario": "nominal", "status": "ok"}, **arrays).save(
        folder / "r"
    )
    return folder / "r.npz"


RENDER = ("--size", "160x120", "--fps", "10", "--no-progress")


def test_glfw_without_a_display_is_one_line_not_sigabrt(result_file, tmp_path) -> None:
    proc = run(
        "render", str(result_file), "--out", "v.mp4", *RENDER, cwd=tmp_path, MUJOCO_GL="glfw"
    )
    line = assert_one_line_error(proc, "MUJOCO_GL=glfw", "DISPLAY", "MUJOCO_GL=egl")
    assert "rps3 render: error:" in line
    assert not list(tmp_path.iterdir())  # nothing written, no temporary file left


def test_simulate_video_with_glfw_without_a_display_fails_before_simulating(tmp_path) -> None:
    proc = run(
        "simulate", "--plant", "analytic", "--duration", "0.05", "--video", "--no-progress",
        "--out", "o", cwd=tmp_path, MUJOCO_GL="glfw",
    )  # fmt: skip
    assert_one_line_error(proc, "MUJOCO_GL=glfw", "MUJOCO_GL=egl")
    assert not (tmp_path / "o").exists()  # refused before the simulation wrote anything


def test_an_invalid_mujoco_gl_is_one_line_for_a_render(result_file, tmp_path) -> None:
    proc = run(
        "render", str(result_file), "--out", "v.mp4", *RENDER, cwd=tmp_path, MUJOCO_GL="bogus"
    )
    assert_one_line_error(proc, "MUJOCO_GL='bogus'", "egl")


def test_a_run_that_renders_nothing_does_not_need_opengl(tmp_path) -> None:
    """MUJOCO_GL=bogus makes ``import mujoco`` raise; ``simulate`` without --video must not
    care (on dfda6ed: exit 1 and a 24-line traceback)."""
    proc = run(
        "simulate", "--plant", "analytic", "--duration", "0.05", "--no-progress", "--out", "o",
        cwd=tmp_path, MUJOCO_GL="bogus",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "o" / "nominal_smc_analytic_50ms.npz").exists()


def test_help_and_example_need_no_opengl(tmp_path) -> None:
    for args in (("simulate", "--help"), ("sweep", "--example")):
        proc = run(*args, cwd=tmp_path, MUJOCO_GL="bogus", timeout=300)
        assert proc.returncode == 0, proc.stderr


@pytest.mark.skipif(bool(ctypes.util.find_library("OSMesa")), reason="libOSMesa is installed")
def test_osmesa_without_the_library_is_one_clean_line(result_file, tmp_path) -> None:
    proc = run(
        "render", str(result_file), "--out", "v.mp4", *RENDER, cwd=tmp_path, MUJOCO_GL="osmesa"
    )
    assert "Exception ignored" not in proc.stderr
    assert_one_line_error(proc, "MUJOCO_GL=osmesa", "libosmesa6", "MUJOCO_GL=egl")


@needs_gl
def test_unset_mujoco_gl_renders_headless(result_file, tmp_path) -> None:
    proc = run(
        "render", str(result_file), "--out", "v.mp4", *RENDER, cwd=tmp_path,
        MUJOCO_GL=None, PYOPENGL_PLATFORM=None,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "v.mp4").stat().st_size > 0


SCRIPT = """
import os, sys
import rps3_mj.cli, rps3_mj.outputs.renderer, rps3_mj.outputs.video
assert "MUJOCO_GL" not in os.environ, os.environ.get("MUJOCO_GL")
assert "mujoco" not in sys.modules  # importing the CLI and the video modules loads no OpenGL
from rps3_mj.outputs import gl_backend
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco/>")
ctx, con, name = gl_backend.create_context(64, 48, m, int(mujoco.mjtFontScale.mjFONTSCALE_100))
con.free(); ctx.free()
print(name)
"""


def test_library_without_mujoco_gl_picks_a_headless_backend() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.pop("DISPLAY", None)  # headless, as on CI: GLFW could not serve it
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if proc.returncode != 0 and "no OpenGL backend works here" in proc.stderr:
        pytest.skip("no OpenGL backend on this machine: " + proc.stderr.strip()[-200:])
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] in ("egl", "osmesa")


def test_probe_of_an_aborting_backend_leaves_this_process_alive(monkeypatch) -> None:
    """GLFW without a display aborts its process: the probe reports it, we live on."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    from rps3_mj.outputs import gl_backend

    problem = gl_backend.probe("glfw")
    assert problem is not None and "MUJOCO_GL=egl" in problem
    assert "\n" not in problem


@pytest.mark.parametrize(
    ("value", "renders", "expect"),
    [
        (None, True, None),
        ("egl", True, None),
        ("EGL ", True, None),
        ("bogus", True, "not an OpenGL backend"),
        ("bogus", False, "not an OpenGL backend"),
        ("disable", True, "turns MuJoCo's OpenGL off"),
        ("disable", False, None),
    ],
)
def test_mujoco_gl_problem(value, renders, expect) -> None:
    from rps3_mj.outputs import gl_backend

    got = gl_backend.mujoco_gl_problem(value, renders=renders)
    assert (got is None) if expect is None else (expect in got)


def test_view_with_an_invalid_mujoco_gl_is_one_line(tmp_path) -> None:
    """dfda6ed: a traceback ending in MuJoCo's RuntimeError (building the parser imported it)."""
    proc = run("view", "--duration", "0.1", cwd=tmp_path, MUJOCO_GL="bogus", timeout=300)
    assert_one_line_error(proc, "rps3 view: error:", "MUJOCO_GL='bogus'")
