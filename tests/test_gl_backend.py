"""The offscreen backend is chosen at the first render, not at import (issue 10: no import-time
side effects): with MUJOCO_GL unset, importing the CLI and the video module leaves the
environment alone, and a render still gets a headless context (EGL or OSMesa)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SCRIPT = """
import os
import rps3_mj.cli, rps3_mj.outputs.video as video
assert "MUJOCO_GL" not in os.environ, os.environ.get("MUJOCO_GL")
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco/>")
ctx, con, name = video._create_gl(64, 48, m, int(mujoco.mjtFontScale.mjFONTSCALE_100),
                                  check_size=False)
con.free(); ctx.free()
print(name)
"""


def test_render_without_mujoco_gl_picks_a_headless_backend() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.pop("DISPLAY", None)  # headless, as on CI: GLFW could not serve it
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    if proc.returncode != 0 and "cannot create an OpenGL context" in proc.stderr:
        pytest.skip("no OpenGL backend on this machine: " + proc.stderr.strip()[-200:])
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] in ("egl", "osmesa")
