"""What models/README.md says about the `home` key of a bare XML load, measured: the massless
file does not hold it bare (legs 2 and 3 leave the platform in one step), load() and the physical
file do."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rps3_mj.mj.loader import MODEL_DIR, load


def _home_step(m: mujoco.MjModel) -> tuple[np.ndarray, float]:
    """(slide accelerations (3,) at the home key (m/s^2), largest leg-tip-to-ball gap after one
    step (m))."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_forward(m, d)
    dof = [
        m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"leg{i}_slide")]
        for i in (1, 2, 3)
    ]
    acc = d.qacc[dof].copy()
    mujoco.mj_step(m, d)
    site = lambda name: d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)]  # noqa: E731
    gap = max(np.linalg.norm(site(f"leg{i}_tip") - site(f"platform_b{i}")) for i in (2, 3))
    return acc, float(gap)


def test_massless_scene_bare_does_not_hold_home() -> None:
    acc, gap = _home_step(mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene_massless.xml")))
    # README: 2.0e6 m/s^2 and 0.49 m (10% margins: a different MuJoCo patch release)
    assert np.abs(acc[1:]).min() == pytest.approx(1.96e6, rel=0.1)
    assert gap == pytest.approx(0.49, rel=0.1)


@pytest.mark.parametrize(
    "name, bare", [("scene_massless.xml", False), ("scene.xml", False), ("scene.xml", True)]
)
def test_home_holds_through_load_and_for_the_physical_file(name, bare) -> None:
    path = MODEL_DIR / name
    m = mujoco.MjModel.from_xml_path(str(path)) if bare else load(path)
    acc, gap = _home_step(m)
    # README: load() 5e-10 m/s^2 and 3e-16 m; bare physical 0.02 m/s^2 and 5e-7 m
    assert np.abs(acc).max() < (0.1 if bare else 1e-8)
    assert gap < (2e-6 if bare else 1e-12)
