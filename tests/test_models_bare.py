"""Every shipped scene loaded bare, as a MuJoCo user opens it (MuJoCo Menagerie's model test).

The bare checks use ``mujoco.MjModel.from_xml_path`` and numpy only, nothing of rps3_mj except
the location of ``models/``: 1 s of random bounded controls from the ``home`` key, no MuJoCo
warning, loop gap <= 1e-6 m at every step. The massless paper files need
``rps3_mj.mjmodel.load()`` (their header says why); their bare failure is asserted too, so the
README's claim about it stays true.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rps3_mj.mj import loader

PHYSICAL = ("scene.xml", "rps3.xml")
MASSLESS = ("scene_massless.xml", "rps3_massless.xml")
#: the issue's requirement for a scene that stays assembled under the viewer's sliders
GAP_LIMIT = 1e-6


def sites(model: mujoco.MjModel, pattern: str) -> list[int]:
    """Ids of the sites ``pattern.format(k)`` for legs k = 1, 2, 3."""
    return [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, pattern.format(k)) for k in (1, 2, 3)
    ]


def rollout(
    model: mujoco.MjModel,
    *,
    full_range: bool,
    seed: int,
    T: float = 1.0,
    amplitude: float = 50.0,
    hold: float = 0.01,
) -> tuple[float, dict[str, int], float]:
    """1 s from the home key; every ``hold`` s new controls: home ctrl +/- ``amplitude`` N
    (Menagerie), or uniform over the actuator range (the viewer's sliders at random; +/-500 N
    when unlimited). Returns the largest tip-to-ball distance over all steps and legs (m), the
    nonzero warning counters and the final platform height (m)."""
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    mujoco.mj_resetDataKeyframe(model, data, key)
    ctrl0 = model.key_ctrl[key].copy()
    limited = model.actuator_ctrllimited.astype(bool)
    lo = np.where(limited, model.actuator_ctrlrange[:, 0], -500.0)
    hi = np.where(limited, model.actuator_ctrlrange[:, 1], 500.0)
    tips, balls = sites(model, "leg{}_tip"), sites(model, "platform_b{}")
    rng = np.random.default_rng(seed)
    every = int(round(hold / model.opt.timestep))
    gap = 0.0
    for k in range(int(round(T / model.opt.timestep))):
        if k % every == 0:
            data.ctrl[:] = (
                rng.uniform(lo, hi)
                if full_range
                else np.clip(ctrl0 + rng.uniform(-amplitude, amplitude, 3), lo, hi)
            )
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        d = np.linalg.norm(data.site_xpos[tips] - data.site_xpos[balls], axis=1).max()
        gap = max(gap, float(d) if np.isfinite(d) else np.inf)
    warnings = {
        mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number
    }
    platform = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    return gap, warnings, float(data.xpos[platform, 2])


def bare(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(loader.MODEL_DIR / name))


@pytest.mark.parametrize("name", PHYSICAL)
@pytest.mark.parametrize("full_range", [False, True], ids=["home+-50N", "slider-range"])
def test_physical_scene_stays_assembled_bare(name: str, full_range: bool) -> None:
    model = bare(name)
    for seed in range(3):
        gap, warnings, zc = rollout(model, full_range=full_range, seed=seed)
        assert not warnings, warnings
        # measured 5.1e-7 m (home +-50 N) and 7.5e-7 m (+-500 N); the floor is MJCF's 6-digit
        # geometry (full precision: 9e-8 m)
        assert gap <= GAP_LIMIT, (seed, gap)
        assert 0.25 < zc < 0.65  # inside the stroke, above the base


@pytest.mark.parametrize("name", PHYSICAL)
def test_physical_scene_rests_on_the_stroke_limits_at_zero_control(name: str) -> None:
    model = bare(name)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(
        model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    )
    data.ctrl[:] = 0.0
    for _ in range(2000):
        mujoco.mj_step(model, data)
    slides = [model.joint(f"leg{k}_slide") for k in (1, 2, 3)]
    lengths = np.array([data.qpos[j.qposadr[0]] for j in slides])
    l_min = np.array([model.jnt_range[j.id, 0] for j in slides])
    assert all(model.jnt_limited[j.id] for j in slides)
    # MuJoCo's default (soft) limits: measured 0.3 mm (leg 1) and 7.1 mm (legs 2, 3) into
    # the limit under the platform's weight; a platform falling through would be metres off
    assert np.all(np.abs(lengths - l_min) < 0.01), lengths - l_min
    assert np.abs(data.qvel).max() < 1e-6  # at rest (measured 5e-11)
    assert not any(w.number for w in data.warning)
    tips, balls = sites(model, "leg{}_tip"), sites(model, "platform_b{}")
    mujoco.mj_kinematics(model, data)
    assert np.linalg.norm(data.site_xpos[tips] - data.site_xpos[balls], axis=1).max() < GAP_LIMIT


@pytest.mark.parametrize("name", PHYSICAL)
def test_physical_home_key_holds_bare(name: str) -> None:
    """The key's ctrl (hold forces, 6 digits) keeps the platform at home for 1 s although the
    hold is an unstable equilibrium (open-loop eigenvalues ~ +-1.5 1/s)."""
    model = bare(name)
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    mujoco.mj_resetDataKeyframe(model, data, key)
    platform = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    mujoco.mj_forward(model, data)
    start = data.xpos[platform].copy()
    for _ in range(1000):
        mujoco.mj_step(model, data)
    # measured 1.3e-5 m; zero control instead falls 0.2 m onto the limits within the second
    assert np.linalg.norm(data.xpos[platform] - start) < 1e-4
    data.ctrl[:] = 0.0
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert start[2] - data.xpos[platform, 2] > 0.1


@pytest.mark.parametrize("name", MASSLESS)
def test_massless_scene_is_rubber_bare_and_sound_through_load(name: str) -> None:
    """What the massless files' header and models/README.md say: bare, the loops come apart
    (measured: 10 m gaps under home +-50 N); through mjmodel.load() they hold (1.7e-9 m)."""
    gap_bare, _, _ = rollout(bare(name), full_range=False, seed=0)
    assert gap_bare > 1e-2
    gap, warnings, _ = rollout(loader.load(loader.MODEL_DIR / name), full_range=False, seed=0)
    assert not warnings and gap < 1e-8  # measured 1.7e-9 m


def test_every_shipped_scene_is_covered() -> None:
    scenes = {p.name for p in loader.MODEL_DIR.glob("*.xml")}
    assert scenes == set(PHYSICAL) | set(MASSLESS), scenes
