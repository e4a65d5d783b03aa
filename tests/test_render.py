"""Offscreen video rendering (rps3_mj.outputs.video): frame count, size, content at projected positions.

Headless: conftest sets MUJOCO_GL=egl before mujoco is imported; tests that need OpenGL skip
with the backend's error otherwise.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj.cli import render as cli_render
from rps3_mj.mj import loader
from rps3_mj.mj import state as mj_state
from rps3_mj.model import kinematics as kin
from rps3_mj.outputs import episodes, gl_backend, renderer, video

imageio = pytest.importorskip("imageio.v3")

SIZE = (320, 240)
FPS = 30.0
DURATION = 0.5
#: Ghost colour for the tests: opaque magenta, absent from the scene (blue platform, grey legs,
#: orange joints, blue-grey floor), so a magenta pixel can only be the ghost.
MAGENTA = np.array([1.0, 0.0, 1.0, 1.0])


def _gl_reason() -> str | None:
    try:
        with renderer.FrameRenderer(width=16, height=16):
            return None
    except gl_backend.GLBackendError as err:
        return f"no OpenGL backend for offscreen rendering: {err}"


_NO_GL = _gl_reason()
needs_gl = pytest.mark.skipif(_NO_GL is not None, reason=_NO_GL or "")


@pytest.fixture(scope="module")
def scene():
    """models/scene.xml with the ghost recoloured opaque magenta."""
    import mujoco

    m = loader.load()
    ghost = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, mj_state.GHOST_BODY)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == ghost:
            m.geom_matid[g] = -1
            m.geom_rgba[g] = MAGENTA
    return m


def _episode(
    t_end: float = DURATION, dz_ref: float = 0.23, zc: float = 0.42, controller: str = "SMC"
) -> episodes.Episode:
    """Platform rising 2 cm and tilting slightly; the ghost ``dz_ref`` higher.

    The defaults keep both in the iso view at 4:3 and apart: the line of sight from the iso
    camera (1.3, -1.3, 1.2) to the platform centre crosses the ghost's height 0.57 m from the
    axis, outside the ghost plate (circumradius 1.15 r x 1.03 = 0.36 m)."""
    t = np.linspace(0.0, t_end, 51)
    x = np.column_stack([0.05 * t, -0.04 * t, zc + 0.04 * t])
    x_ref = x + [0.0, 0.0, dz_ref]
    p = Params()
    F = np.column_stack([200 + 100 * t, 150 - 300 * t, 100 * np.sin(8 * t)])
    return episodes.Episode(
        t, kin.full_pose(x, p), kin.full_pose(x_ref, p), F, controller=controller, scenario="test"
    )


def _patch(frame: np.ndarray, colrow: np.ndarray, half: int = 2) -> np.ndarray:
    """Median RGB (0-255) of a (2 half + 1)^2 patch: yuv420p halves the chroma resolution and
    H.264 blurs edges, so a single pixel is not reliable."""
    c, r = np.round(colrow).astype(int)
    return np.median(frame[r - half : r + half + 1, c - half : c + half + 1].reshape(-1, 3), axis=0)


def _is_magenta(rgb: np.ndarray) -> bool:
    # opaque magenta under the head- and key lights: R and B high, G far below both. 60 levels
    # of margin exceeds the H.264 colour error (measured < 15 levels on flat patches).
    return bool(rgb[0] > rgb[1] + 60 and rgb[2] > rgb[1] + 60)


def _is_platform_blue(rgb: np.ndarray) -> bool:
    # platform material rgba (0.20, 0.45, 0.80): blue dominant, red lowest; 40 levels margin
    return bool(rgb[2] > rgb[0] + 40 and rgb[2] > rgb[1] + 10)


# ----------------------------------------------------------------------------------------------
# pure functions (no GL)


def test_frame_times_count_and_slowmo():
    # 0.5 s at 30 fps: frames at 0, 1/30, ..., 15/30 -> 16 frames, the last at 0.5 s exactly
    t = episodes.frame_times(0.0, 0.5, 30.0)
    assert t.shape == (16,)
    assert t[-1] == pytest.approx(0.5, abs=1e-12)
    # slowmo 2: one video second covers 0.5 simulated seconds -> twice the frames
    assert episodes.frame_times(0.0, 0.5, 30.0, slowmo=2.0).shape == (31,)
    with pytest.raises(ValueError, match="slowmo must be positive"):
        episodes.frame_times(0.0, 1.0, 30.0, slowmo=0.0)


def test_force_colors_diverging():
    c = renderer.force_colors([-100.0, 0.0, 100.0, 1e6], 100.0)
    assert c.shape == (4, 4)
    assert c[0, 2] > c[0, 0]  # pulling: blue
    assert c[2, 0] > c[2, 2]  # pushing: red
    assert np.allclose(c[1, :3], c[1, 0])  # zero: grey
    np.testing.assert_array_equal(c[3], c[2])  # clipped at f_max


def test_parse_size():
    assert renderer.parse_size("1280x720") == (1280, 720)
    with pytest.raises(ValueError, match="even"):
        renderer.parse_size("321x240")
    with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
        renderer.parse_size("big")


def test_episode_validation_and_default_error():
    ep = _episode()
    # default error = x - x_ref of x = (phi, theta, Zc): only Zc differs, by -dz_ref
    np.testing.assert_allclose(ep.error[:, 2], -0.23, atol=1e-12)
    np.testing.assert_allclose(ep.error[:, :2], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match=r"q must have shape \(51, 6\)"):
        episodes.Episode(ep.t, ep.q[:, :5], ep.q_ref, ep.F)
    with pytest.raises(ValueError, match="strictly increasing"):
        episodes.Episode(ep.t[::-1], ep.q, ep.q_ref, ep.F)


def test_episode_from_result_drops_diverged_tail():
    n = 10
    t = np.arange(n) * 0.01
    x = np.tile([0.0, 0.0, 0.5], (n, 1))
    x[-2:] = np.nan  # a diverged run
    res = {
        "t": t,
        "x": x,
        "x_ref": np.tile([0.0, 0.0, 0.5], (n, 1)),
        "F": np.ones((n, 3)),
        "e": np.zeros((n, 3)),
        "metadata": {
            "controller": "fl",
            "scenario": "nominal",
            "status": "diverged",
            "error": "simulation diverged at t = 0.0700 s (analytic plant, fl): platform left "
            "the workspace",
        },
    }
    ep = episodes.Episode.from_result(res)
    assert ep.t.shape == (n - 2,)
    assert (ep.controller, ep.scenario) == ("FL", "nominal")
    # when and why, from the last recorded sample and the run's error message
    assert ep.divergence == "diverged at t = 0.07 s: platform left the workspace"
    top_labels, top_values, _, _ = renderer.overlay_texts(ep, 0.0, np.zeros(3), np.zeros(3))
    # one "status" label, the text wrapped beside it so that it stays within a narrow panel
    labels, values = top_labels.split("\n"), top_values.split("\n")
    assert len(labels) == len(values) and labels[3] == "status" and not any(labels[4:])
    assert values[3] == "diverged at t = 0.07 s:"
    assert " ".join(values[3:]) == ep.divergence
    assert max(len(v) for v in values[3:]) <= renderer.STATUS_LINE_CHARS
    # the same samples in a run whose status is ok: damage, refused with the first bad sample
    res["metadata"] = {"controller": "fl", "status": "ok"}
    with pytest.raises(
        ValueError, match=r"x\[8\] = \[nan, nan, nan\] is not finite \(t = 0.08 s\)"
    ):
        episodes.Episode.from_result(res)


def test_render_video_never_replaces_a_file_without_overwrite(tmp_path):
    out = tmp_path / "clip.mp4"
    out.write_bytes(b"not ours")
    # refused before any OpenGL context or ffmpeg is started, the file untouched
    with pytest.raises(FileExistsError, match=r"clip\.mp4 already exists; not replaced"):
        video.render_video(_episode(), out, size=SIZE, overwrite=False)
    assert out.read_bytes() == b"not ours"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4"]


# ----------------------------------------------------------------------------------------------
# rendering


@needs_gl
def test_clip_frames_size_and_content(scene, tmp_path):
    ep = _episode()
    calls = []
    stats = video.render_video(
        ep,
        tmp_path / "clip.mp4",
        fps=FPS,
        size=SIZE,
        model=scene,
        progress=lambda k, n: calls.append((k, n)),
    )
    n = len(episodes.frame_times(0.0, DURATION, FPS))
    assert stats.frames == n == 16
    assert calls[-1] == (n, n) and len(calls) == n
    frames = np.stack(list(imageio.imiter(tmp_path / "clip.mp4")))
    assert frames.shape == (n, SIZE[1], SIZE[0], 3)
    # not blank: a rendered scene has many distinct intensities (a blank/failed frame has ~1)
    assert all(f.std() > 10 for f in frames)

    # where the ghost and platform must be: project their world positions with the camera of
    # the same frames (re-rendered with FrameRenderer, whose poses follow the same path)
    t_frames = episodes.frame_times(0.0, DURATION, FPS)
    with renderer.FrameRenderer(scene, width=SIZE[0], height=SIZE[1]) as fr:
        for k in (0, n - 1):
            x = np.array([np.interp(t_frames[k], ep.t, ep.q[:, j]) for j in kin.X_INDEX])
            x_ref = np.array([np.interp(t_frames[k], ep.t, ep.q_ref[:, j]) for j in kin.X_INDEX])
            fr.set_state(0, kin.full_pose(x, fr.params), kin.full_pose(x_ref, fr.params), ep.F[0])
            direct = fr.render(None).copy()
            ghost_px = fr.project(fr.body_position(mj_state.GHOST_BODY))
            plat_px = fr.project(fr.body_position("platform"))
            # the positions come from set_state's pose (mj_forward), not from q by accident
            np.testing.assert_allclose(
                fr.body_position(mj_state.GHOST_BODY)[2], x_ref[2], atol=1e-9
            )
            for img in (direct, frames[k]):
                assert _is_magenta(_patch(img, ghost_px)), _patch(img, ghost_px)
                assert _is_platform_blue(_patch(img, plat_px)), _patch(img, plat_px)
                assert not _is_magenta(_patch(img, plat_px))
            # the ghost is 0.23 m above: on screen it is above the platform
            assert ghost_px[1] < plat_px[1] - 10


@needs_gl
def test_projection_matches_camera_convention(scene):
    """A point straight ahead of the camera lands at the image centre, and a point above it
    in a higher row number... i.e. upward in the world is upward (smaller row) on screen."""
    with renderer.FrameRenderer(scene, width=SIZE[0], height=SIZE[1], camera="iso") as fr:
        q = kin.full_pose([0.0, 0.0, 0.5], fr.params)
        fr.set_state(0, q, q, np.zeros(3))
        import mujoco

        scene = fr._panels[0].scene
        cam = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])  # the mono view
        ahead = np.asarray(cam.pos) + 2.0 * np.asarray(cam.forward)
        np.testing.assert_allclose(fr.project(ahead), [SIZE[0] / 2, SIZE[1] / 2], atol=1e-6)
        above = fr.project(ahead + 0.1 * np.asarray(cam.up))
        assert above[1] < SIZE[1] / 2


@needs_gl
def test_side_by_side_panels(scene, tmp_path):
    # left: ghost 0.23 m above the platform; right: another height, ghost 0.1 m above
    left, right = _episode(), _episode(dz_ref=0.1, zc=0.5, controller="FL")
    stats = video.render_video(
        [left, right], tmp_path / "sbs.mp4", fps=FPS, size=(480, 240), model=scene, slowmo=0.5
    )
    frames = list(imageio.imiter(tmp_path / "sbs.mp4"))
    # slowmo 0.5 = double speed: 0.5 s of simulation at 15 simulated frames/s -> 8 frames
    assert stats.frames == len(frames) == 8
    f = frames[0]
    assert f.shape == (240, 480, 3)
    # both panels show a ghost, and they differ
    magenta = (f[..., 0].astype(int) - f[..., 1] > 60) & (f[..., 2].astype(int) - f[..., 1] > 60)
    assert magenta[:, :240].sum() > 50 and magenta[:, 240:].sum() > 50
    assert np.abs(f[:, :240].astype(int) - f[:, 240:]).mean() > 1.0


@needs_gl
def test_render_from_args_with_saved_result(tmp_path):
    from rps3_mj.sim.results import ARRAY_FIELDS, Result

    n = 16
    t = np.arange(n) / 30.0
    x = np.column_stack([0.02 * np.sin(t), np.zeros(n), 0.5 + 0.01 * t])
    arrays = {k: np.full((n, w) if w > 1 else (n,), np.nan) for k, w in ARRAY_FIELDS.items()}
    arrays.update(t=t, x=x, x_ref=x, e=np.zeros((n, 3)), F=np.full((n, 3), 170.0))
    Result(metadata={"controller": "smc", "scenario": "nominal"}, **arrays).save(tmp_path / "r")
    parser = argparse.ArgumentParser()
    cli_render.add_render_arguments(parser)
    args = parser.parse_args(
        [
            str(tmp_path / "r.npz"),
            "--out",
            str(tmp_path / "v.mp4"),
            "--size",
            "160x120",
            "--camera",
            "side",
        ]
    )
    out = cli_render.render_from_args(args)
    assert out == tmp_path / "v.mp4"
    frames = list(imageio.imiter(out))
    assert len(frames) == n and frames[0].shape == (120, 160, 3)


@needs_gl
def test_bad_camera_and_size(scene, tmp_path):
    with pytest.raises(ValueError, match="camera 'nope' not in the scene"):
        video.render_video(_episode(), tmp_path / "x.mp4", size=SIZE, camera="nope", model=scene)
    assert not (tmp_path / "x.mp4").exists()


def test_missing_backend_says_what_to_install(tmp_path):
    """With a backend that cannot work here, the error names the packages to install."""
    # MUJOCO_GL=osmesa without libOSMesa: the backend's probe fails in its subprocess and
    # the GLBackendError gives the fix
    code = (
        "try:\n"
        "    from rps3_mj.outputs import renderer\n"
        "    renderer.FrameRenderer(width=16, height=16)\n"
        "except Exception as e:\n"
        "    print('ERR', type(e).__name__, e)\n"
        "else:\n"
        "    print('OK')\n"
    )
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    import ctypes.util

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here, so the osmesa backend may work")
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).parent,
        check=False,
    )
    assert "ERR" in out.stdout, out.stdout + out.stderr
    assert "GLBackendError" in out.stdout
    assert "libosmesa6" in out.stdout and "libegl1" in out.stdout
