"""rps3 view: the viewer loop (with a stand-in window), the no-display error, and the real
MuJoCo viewer under Xvfb with a screenshot checked for the platform and the reference ghost."""

from __future__ import annotations

import dataclasses
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from rps3_mj import Params, SimulationDiverged
from rps3_mj.cli import main
from rps3_mj.mj import loader
from rps3_mj.mj import state as mj_state
from rps3_mj.model import kinematics as kin
from rps3_mj.outputs import viewer
from rps3_mj.studies import scenarios


class FakeWindow:
    """Stands in for mujoco.viewer's Handle; closes itself after ``syncs`` refreshes."""

    def __init__(self, syncs: int | None = None) -> None:
        self.limit, self.syncs, self.closed = syncs, 0, False

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> FakeWindow:
        self.model, self.data = model, data
        return self

    def is_running(self) -> bool:
        return not self.closed and (self.limit is None or self.syncs < self.limit)

    def sync(self) -> None:
        self.syncs += 1

    def close(self) -> None:
        self.closed = True


def test_loop_tracks_and_shows_the_reference() -> None:
    sc = scenarios.get("nominal")
    window = FakeWindow()
    stats = viewer.view(sc, "smc", duration=1.0, realtime=False, launch=window)
    assert stats.sim_time == pytest.approx(1.0) and stats.control_steps == 1000
    assert not stats.closed_by_user and window.closed and stats.syncs == window.syncs >= 1
    # the same closed loop as rps3 simulate: SMC has reached the reference (|e| < 2 mrad/1 mm
    # bands of the scenario) and the stiffened loops hold (simulate: ~1e-9 m)
    assert max(stats.max_abs_error[:2]) < 2e-3 and stats.max_abs_error[2] < 1e-3
    assert stats.max_loop_gap < 1e-8
    # the window shows the massless paper scene loaded through mjmodel.load (stiffened)
    m = window.model
    assert loader.params_from_model(m) == Params()
    ghost = m.body_mocapid[m.body(mj_state.GHOST_BODY).id]
    q_ref = kin.full_pose(sc.reference(stats.sim_time).x, sc.plant_params)
    np.testing.assert_allclose(window.data.mocap_pos[ghost], q_ref[:3], atol=1e-12)
    q_mj, _ = mj_state.platform_pose(m, window.data)
    assert np.abs(q_mj[:3] - q_ref[:3]).max() < 1e-3  # platform at its ghost


def test_closing_the_window_ends_the_session() -> None:
    window = FakeWindow(syncs=3)
    stats = viewer.view(
        scenarios.get("nominal"), "fl", duration=None, realtime=False, launch=window
    )
    assert stats.closed_by_user and stats.syncs == 3 and 0 < stats.sim_time < 1.0


def test_viewer_refuses_parameters_it_has_no_scene_for() -> None:
    sc = dataclasses.replace(scenarios.get("nominal"), plant_params=Params(R=0.41))
    with pytest.raises(ValueError, match=r"differ from those of models/scene_massless\.xml"):
        viewer.view(sc, "smc", duration=0.1, realtime=False, launch=FakeWindow())


def test_divergence_is_reported_with_its_time() -> None:
    sc = scenarios.get("nominal")
    m = viewer.scene_model(sc.plant_params)
    slide = [m.joint(f"leg{k}_slide").id for k in (1, 2, 3)]
    m.jnt_limited[slide] = 1  # a stroke the reference leaves within the first second
    m.jnt_range[slide] = [0.40, 0.56]
    with pytest.raises(SimulationDiverged, match="slide range") as err:
        viewer.view(sc, "smc", duration=2.0, realtime=False, model=m, launch=FakeWindow())
    assert 0.0 < err.value.time < 2.0


def test_no_display_is_a_one_line_error(monkeypatch, capsys) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform == "darwin":
        pytest.skip("macOS has no DISPLAY variable")
    assert main(["view", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rps3 view: error: no display"), err


def test_unreachable_display_is_a_one_line_error() -> None:
    env = dict(os.environ, DISPLAY=":9999")  # no X server there
    env.pop("WAYLAND_DISPLAY", None)
    if sys.platform == "darwin":
        pytest.skip("macOS has no DISPLAY variable")
    r = subprocess.run(
        [sys.executable, "-c", "from rps3_mj.cli import main; raise SystemExit(main(['view']))"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "cannot open the display ':9999'" in r.stderr, r.stderr


# ----------------------------------------------------------------------------------------------
# the real viewer under Xvfb

MAGENTA = (1.0, 0.0, 1.0)
GREEN = (0.0, 1.0, 0.0)


def read_xwd(blob: bytes) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an ``xwd`` dump of a TrueColor screen (X11 XWDFileHeader: 25
    big-endian CARD32, then the window name, ncolors 12-byte colour entries, the pixels)."""
    f = struct.unpack(">25I", blob[:100])
    header, width, height, byte_order, bpp, line, ncolors = (
        f[0],
        f[4],
        f[5],
        f[7],
        f[11],
        f[12],
        f[19],
    )
    masks = f[14:17]
    k = bpp // 8
    start = header + 12 * ncolors
    raw = np.frombuffer(blob[start : start + line * height], np.uint8).reshape(height, line)
    px = raw[:, : width * k].reshape(height, width, k).astype(np.uint32)
    value = sum(px[..., i] << (8 * (i if byte_order == 0 else k - 1 - i)) for i in range(k))
    out = []
    for mask in masks:
        shift = (mask & -mask).bit_length() - 1
        out.append(((value & mask) >> shift).astype(np.uint8))
    return np.stack(out, axis=-1)


def count(rgb: np.ndarray, colour: tuple[float, float, float]) -> int:
    """Pixels whose channels are high (> 140) where ``colour`` is 1 and low (< 90) where 0."""
    hi = np.array(colour) > 0.5
    c = rgb.astype(int)
    return int(np.sum(np.all(np.where(hi, c > 140, c < 90), axis=-1)))


def recoloured_models(tmp: Path) -> Path:
    """A copy of models/ whose massless platform is magenta and whose ghost is opaque green
    (colours that appear nowhere else in the scene or the viewer's panels)."""
    dst = tmp / "models"
    shutil.copytree(loader.MODEL_DIR, dst)
    mech = dst / "rps3_massless.xml"
    mech.write_text(
        mech.read_text().replace(
            'name="platform_mat" rgba="0.2 0.45 0.8 1"', 'name="platform_mat" rgba="1 0 1 1"'
        )
    )
    scene = dst / "scene_massless.xml"
    scene.write_text(
        scene.read_text().replace(
            'name="ghost_mat" rgba="0.2 0.9 0.3 0.35"', 'name="ghost_mat" rgba="0 1 0 1"'
        )
    )
    assert "1 0 1 1" in mech.read_text() and "0 1 0 1" in scene.read_text()
    return dst


@pytest.fixture()
def xvfb(tmp_path: Path):
    """A private Xvfb display (skips when Xvfb or xwd is not installed)."""
    for tool in ("Xvfb", "xwd"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed (apt-get install xvfb x11-apps)")
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as pipe:
        number = pipe.readline().strip()
    if not number:
        proc.kill()
        pytest.skip("Xvfb did not start")
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def test_view_under_xvfb_shows_platform_and_ghost(xvfb: str, tmp_path: Path) -> None:
    env = dict(os.environ, DISPLAY=xvfb, RPS3_MODELS=str(recoloured_models(tmp_path)))
    cmd = [
        sys.executable,
        "-c",
        (
            "from rps3_mj.cli import main; raise SystemExit(main("
            "['view', '--scenario', 'nominal', '--controller', 'fl', '--duration', '4']))"
        ),
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    best = (0, 0)
    try:
        deadline = time.monotonic() + 240.0  # startup + 4 s simulated on a loaded machine
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
            shot = subprocess.run(
                ["xwd", "-root", "-silent", "-display", xvfb],
                capture_output=True,
                timeout=30,
                check=False,
            )
            if shot.returncode != 0 or proc.poll() is not None:
                continue
            rgb = read_xwd(shot.stdout)
            best = max(best, (count(rgb, MAGENTA), count(rgb, GREEN)))
            if min(best) > 300:
                break
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "4.00 s simulated" in out, out
    # the platform plate and the ghost plate cover thousands of pixels at the viewer's default
    # distance (measured ~20000 each); 300 rules out stray UI pixels
    assert best[0] > 300 and best[1] > 300, best
