"""A wheel that works anywhere: build it, install it in a fresh virtual environment, and run the
main job and a short video from an empty folder (no checkout, no RPS3_MODELS).

To stay fast and offline, the fresh environment gets the dependencies of the running one through
a ``.pth`` file added AFTER the wheel is installed (so pip never sees, let alone touches, this
environment's packages). ``.ci/run`` does the same once more with a real dependency install.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from test_render import needs_gl

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(
    cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600
) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv with the wheel of this checkout installed; returns its ``bin`` folder."""
    if shutil.which("git") is None and not (ROOT / "pyproject.toml").exists():
        pytest.skip("no source tree")
    tmp = tmp_path_factory.mktemp("wheel")
    env = {k: v for k, v in os.environ.items() if k not in ("RPS3_MODELS", "PYTHONPATH")}
    src = tmp / "src"  # a clean copy: no build/ or egg-info of the checkout leaks in
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            "build",
            "dist",
            "*.egg-info",
            "__pycache__",
            ".pytest_cache",
            ".hypothesis",
            "rps3_out",
            "out",
        ),
    )
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "-w",
            str(tmp / "dist"),
            str(src),
        ],
        tmp,
        env,
    )
    (wheel,) = (tmp / "dist").glob("rps3_mj-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env)
    py = venv / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            str(wheel),
        ],
        tmp,
        env,
    )
    purelib = _run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp, env
    ).stdout.strip()
    deps = [p for p in site.getsitepackages() + [sysconfig.get_path("purelib")] if Path(p).is_dir()]
    (Path(purelib) / "zz_test_dependencies.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    return venv / "bin"


def test_wheel_ships_the_models_and_runs_from_an_empty_folder(installed, tmp_path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("RPS3_MODELS", "PYTHONPATH")}
    env.setdefault("MUJOCO_GL", "egl")
    where = _run(
        [
            str(installed / "python"),
            "-c",
            (
                "import rps3_mj, rps3_mj.mj.loader as l; print(rps3_mj.__file__); "
                "print(l.MODEL_DIR); print(sorted(p.name for p in l.MODEL_DIR.iterdir()))"
            ),
        ],
        tmp_path,
        env,
    ).stdout.splitlines()
    venv = installed.parent
    assert Path(where[0]).is_relative_to(venv), where  # the wheel, not this checkout
    assert Path(where[1]).is_relative_to(venv), where
    # every file of models/ is in the package (globs pick up files added later)
    shipped = {
        p.relative_to(Path(where[1])).as_posix() for p in Path(where[1]).rglob("*") if p.is_file()
    }
    source = {
        p.relative_to(ROOT / "models").as_posix()
        for p in (ROOT / "models").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert source <= shipped, source - shipped
    # the main job (MuJoCo plant: loads the shipped MJCF) from an empty folder
    proc = _run(
        [str(installed / "rps3"), "simulate", "--duration", "0.2", "--no-progress"], tmp_path, env
    )
    assert "SMC (mujoco)" in proc.stdout
    assert (tmp_path / "rps3_out" / "nominal_smc_mujoco_200ms.npz").is_file()


@needs_gl
def test_wheel_renders_a_video_from_an_empty_folder(installed, tmp_path) -> None:
    imageio = pytest.importorskip("imageio.v3")
    env = {k: v for k, v in os.environ.items() if k not in ("RPS3_MODELS", "PYTHONPATH")}
    env.setdefault("MUJOCO_GL", "egl")
    _run(
        [
            str(installed / "rps3"),
            "simulate",
            "--plant",
            "analytic",
            "--controller",
            "smc",
            "--duration",
            "0.2",
            "--video",
            "--size",
            "96x64",
            "--fps",
            "10",
            "--no-progress",
        ],
        tmp_path,
        env,
    )
    frames = imageio.imread(tmp_path / "rps3_out" / "nominal_smc_analytic_200ms.mp4")
    assert frames.shape == (3, 64, 96, 3)
    _run(
        [
            str(installed / "rps3"),
            "render",
            "rps3_out/nominal_smc_analytic_200ms.npz",
            "--out",
            "again.mp4",
            "--size",
            "96x64",
            "--fps",
            "10",
            "--no-progress",
        ],
        tmp_path,
        env,
    )
    assert imageio.imread(tmp_path / "again.mp4").shape == (3, 64, 96, 3)


def test_wheel_report_needs_from_and_reads_a_docs_folder(installed, tmp_path) -> None:
    """The wheel does not ship the committed results: without --from ``rps3 report`` says so in
    one line (exit 2); with --from a docs folder it writes the page (the template ships)."""
    env = {k: v for k, v in os.environ.items() if k not in ("RPS3_MODELS", "PYTHONPATH")}
    proc = subprocess.run(
        [str(installed / "rps3"), "report", "--out", "r.html"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "--from" in lines[0], proc.stderr
    src = tmp_path / "docs"
    shutil.copytree(ROOT / "docs" / "model_vs_mujoco", src / "model_vs_mujoco")
    _run([str(installed / "rps3"), "report", "--out", "r.html", "--from", str(src)], tmp_path, env)
    html = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "Analytic model vs MuJoCo" in html and "Bare-scene checks" in html
