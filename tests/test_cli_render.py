"""`rps3 simulate --video` and `rps3 render` end to end (short analytic runs, tiny frames)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_render import needs_gl

from rps3_mj.cli import main

imageio = pytest.importorskip("imageio.v3")


@needs_gl
def test_simulate_video_and_render(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "simulate",
            "--plant",
            "analytic",
            "--duration",
            "0.4",
            "--video",
            "--size",
            "160x120",
            "--fps",
            "10",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    video = out / "nominal_analytic_400ms.mp4"
    frames = imageio.imread(video)
    # real-time playback: frames at 0, 0.1, ..., 0.4 s -> 5 frames; --size is the whole frame,
    # which holds the SMC and FL panels side by side (80 px each)
    assert frames.shape == (5, 120, 160, 3)
    for panel in (frames[:, :, :80], frames[:, :, 80:]):
        assert panel.std() > 5.0  # not blank (a uniform panel has std ~0)
    assert "nominal_analytic_400ms.mp4" in capsys.readouterr().out

    single = tmp_path / "smc.mp4"
    code = main(
        [
            "render",
            str(out / "nominal_smc_analytic_400ms.npz"),
            "-o",
            str(single),
            "--size",
            "160x120",
            "--fps",
            "10",
            "--slowmo",
            "2",
            "--no-progress",
        ]
    )
    assert code == 0
    frames = imageio.imread(single)
    # slow motion x2: 0.4 s of simulation last 0.8 s -> 9 frames at 10 fps; one panel
    assert frames.shape == (9, 120, 160, 3)
    # uint8 frames are always finite: check the content instead (not a blank panel)
    assert frames.dtype == np.uint8 and frames.std() > 5.0


def test_render_missing_file_is_a_clear_error(tmp_path, capsys):
    code = main(["render", str(tmp_path / "nope.npz"), "-o", str(tmp_path / "v.mp4")])
    assert code == 2
    assert "nope.npz" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# issue 17: every path a new user tries ends in one clear line; no silently shorter video.
# Each test below failed on dfda6ed (noted per test).


def _save(folder, name, *, n=1001, dt=0.01, status="ok", edit=None, error=None):
    """A saved 'ok' (or 'diverged') result of ``n`` samples at ``dt`` s; ``edit(arrays)``
    damages it."""
    from rps3_mj.sim.results import ARRAY_FIELDS, Result

    t = np.arange(n) * dt
    x = np.column_stack([0.05 * np.sin(t), 0.05 * np.cos(t), 0.5 + 0.02 * np.sin(t)])
    arrays = {k: np.zeros((n, w) if w > 1 else (n,)) for k, w in ARRAY_FIELDS.items()}
    arrays.update(t=t, x=x, x_ref=x.copy(), F=np.full((n, 3), 170.0))
    if edit is not None:
        edit(arrays)
    meta = {"controller": "smc", "scenario": "nominal", "status": status}
    if error is not None:
        meta["error"] = error
    Result(metadata=meta, **arrays).save(folder / name)
    return folder / f"{name}.npz"


def _one_line(proc, *needles):
    from test_cli_safety import assert_one_line_error

    return assert_one_line_error(proc, *needles)


SMALL = ("--size", "320x240", "--fps", "2", "--no-progress")


@needs_gl
def test_nan_in_x_is_refused_with_the_first_bad_sample(tmp_path):
    """dfda6ed: a 10 s result with NaN in x[100:200] gave a 3-frame video, exit 0."""
    from test_gl_backend import run

    src = _save(tmp_path, "r", edit=lambda a: a["x"].__setitem__(slice(100, 200), np.nan))
    proc = run("render", str(src), "--out", "new/v.mp4", *SMALL, cwd=tmp_path)
    _one_line(proc, "r.npz", "x[100]", "not finite", "t = 1 s")
    assert not (tmp_path / "new").exists()  # refused before any folder or file was made


@needs_gl
def test_nan_in_t_is_refused(tmp_path):
    """dfda6ed: NaN in t[10] gave a 1-frame video, exit 0."""
    from test_gl_backend import run

    src = _save(tmp_path, "r", edit=lambda a: a["t"].__setitem__(10, np.nan))
    _one_line(run("render", str(src), "--out", "v.mp4", *SMALL, cwd=tmp_path), "t[10]")


@needs_gl
def test_a_diverged_run_says_when_and_why(tmp_path):
    """dfda6ed: rendered up to the divergence, nothing in the message said so."""
    from test_gl_backend import run

    error = "simulation diverged at t = 5.0000 s (analytic plant, smc): platform left the workspace"
    src = _save(tmp_path, "d", n=501, status="diverged", error=error)
    proc = run("render", str(src), "--out", "v.mp4", *SMALL, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "d.npz diverged at t = 5 s: platform left the workspace" in proc.stdout
    assert imageio.imread(tmp_path / "v.mp4").shape[0] == 11  # 0, 0.5, ..., 5 s at 2 fps


@needs_gl
def test_a_pose_far_outside_is_refused_before_mujoco_sees_it(tmp_path):
    """dfda6ed: Zc = 1e30 printed ~100 MuJoCo 'WARNING: Inertia matrix' lines first."""
    from test_gl_backend import run

    src = _save(tmp_path, "r", edit=lambda a: a["x"].__setitem__((500, 2), 1e30))
    proc = run("render", str(src), "--out", "v.mp4", *SMALL, cwd=tmp_path)
    _one_line(proc, "x[500]", "1e+30 m from the base")
    assert "WARNING" not in proc.stdout + proc.stderr


@needs_gl
@pytest.mark.skipif(not Path("/proc/self").exists(), reason="no /proc")
def test_an_unwritable_output_folder_is_one_line_before_the_first_frame(tmp_path):
    """dfda6ed: ffmpeg's own error lines, then '[Errno 32] Broken pipe'."""
    from test_gl_backend import run

    src = _save(tmp_path, "r")
    _one_line(
        run("render", str(src), "--out", "/proc/x.mp4", *SMALL, cwd=tmp_path),
        "no file can be created in /proc",
    )


@needs_gl
def test_missing_output_folders_are_created_and_said(tmp_path):
    """dfda6ed: created silently (at the filesystem root for --out /nonexistent_dir/x.mp4)."""
    from test_gl_backend import run

    src = _save(tmp_path, "r", n=101)
    out = tmp_path / "new" / "deeper" / "v.mp4"
    proc = run("render", str(src), "--out", str(out), *SMALL, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"created the folder {tmp_path / 'new'}" in proc.stdout
    assert out.stat().st_size > 0


@needs_gl
@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (("--fps", "1e-9"), "fps must be at least 0.001"),  # dfda6ed: ffmpeg '-r 0', broken pipe
        (("--slowmo", "1e-12"), "in 1 frame"),  # dfda6ed: a 1-frame video of 10 s, exit 0
        (("--size", "16384x16384"), "16384x16384"),  # dfda6ed: ffmpeg refused, broken pipe
    ],
)
def test_odd_video_options_are_one_line(tmp_path, option, needle):
    from test_gl_backend import run

    src = _save(tmp_path, "r")
    args = ("--no-progress", *option)
    _one_line(run("render", str(src), "--out", "v.mp4", *args, cwd=tmp_path), needle)
    assert not (tmp_path / "v.mp4").exists()


@needs_gl
def test_panels_too_narrow_for_the_overlay_leave_it_out_and_say_so(tmp_path):
    """dfda6ed: five results at 640x360 drew each overlay across its neighbour, silently (at
    most four side by side now: four at 480x270 are as narrow)."""
    from test_gl_backend import run

    src = _save(tmp_path, "r", n=101)
    proc = run("render", *[str(src)] * 4, "--out", "v.mp4", *SMALL[2:], "--size", "480x270",
               cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "no overlay: panels of 120 px are narrower than the 180 px" in proc.stdout
