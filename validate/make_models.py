"""Regenerate the generated files of models/: the mechanism files and the visual meshes.

Usage: python validate/make_models.py [--out models] [--measure]

``models/rps3.xml`` (physical legs) and ``models/rps3_massless.xml`` (the paper's massless legs)
are ``rps3_mj.mjmodel.model_xml(name)`` verbatim, ``models/assets/*.stl`` are
``rps3_mj.mjmodel.visual_meshes()`` (tests check all of them are current). Deterministic: the
same code gives the same bytes. ``models/scene.xml`` and ``models/scene_massless.xml`` are
written by hand and include them. Each file is written to a temporary name in the same folder
and then renamed.

``--measure`` prints, for every shipped scene, what a bare load gives (the table of
models/README.md, "What a bare XML load gives"): the relative error of the bare model's
instantaneous leg accelerations against the stiffened full-precision model of
``mjmodel.load()`` at random states, and 1 s rollouts from the ``home`` key (MuJoCo Menagerie's
model test) with their largest loop gap and MuJoCo warnings.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rps3_mj.mj import analysis, builder, loader
from rps3_mj.mj.index import ModelIndex
from rps3_mj.model import kinematics as kin

#: The scenes shipped in models/ (each includes one mechanism file).
SCENES: tuple[str, ...] = ("scene.xml", "scene_massless.xml")


def _write(path: Path, blob: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


def random_states(rng: np.random.Generator, n: int, params: Any) -> list[tuple[Any, Any, Any]]:
    """n states (q, S, F) inside the stroke: |phi|, |theta| <= 0.12 rad, Zc in [0.4, 0.55] m,
    |S| <= 0.3 m/s, F = hold forces +/- 200 N."""
    hold = builder.hold_forces(params)
    out = []
    while len(out) < n:
        x = [rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), rng.uniform(0.4, 0.55)]
        q = kin.full_pose(x, params)
        l = kin.leg_lengths(q, params)
        if params.l_min is not None and not (params.l_min < l.min() and l.max() < params.l_max):
            continue
        out.append((q, rng.uniform(-0.3, 0.3, 3), hold + rng.uniform(-200.0, 200.0, 3)))
    return out


def accel_errors(path: Path, n: int = 200, seed: int = 0) -> np.ndarray:
    """(n,) max |l''_bare - l''_load| / max |l''_load| at random states (bare = from_xml_path)."""
    bare = mujoco.MjModel.from_xml_path(str(path))
    good = loader.load(path)
    params = loader.params_from_model(good)
    db, dg = mujoco.MjData(bare), mujoco.MjData(good)
    errs = []
    for q, S, F in random_states(np.random.default_rng(seed), n, params):
        a_good = analysis.slide_accelerations(good, dg, q, S, F, params=params)
        a_bare = analysis.slide_accelerations(bare, db, q, S, F, params=params)
        errs.append(np.abs(a_bare - a_good).max() / np.abs(a_good).max())
    return np.array(errs)


def rollout(
    model: mujoco.MjModel,
    *,
    full_range: bool,
    seed: int = 0,
    T: float = 1.0,
    amplitude: float = 50.0,
    hold: float = 0.01,
) -> dict[str, Any]:
    """1 s from the ``home`` key with random controls held ``hold`` s: home ctrl +/- amplitude
    (Menagerie's test), or uniform over the actuator range (+/-1000 N when unlimited: the
    viewer's sliders at random). Largest loop gap over every step (m), warning counters."""
    data = mujoco.MjData(model)
    key = model.key("home").id
    mujoco.mj_resetDataKeyframe(model, data, key)
    ctrl0 = model.key_ctrl[key].copy()
    limited = model.actuator_ctrllimited.astype(bool)
    lo = np.where(limited, model.actuator_ctrlrange[:, 0], -1000.0)
    hi = np.where(limited, model.actuator_ctrlrange[:, 1], 1000.0)
    ix = ModelIndex.of(model)
    tips, balls = ix.tip_sites, ix.ball_sites
    rng = np.random.default_rng(seed)
    every = int(round(hold / model.opt.timestep))
    gap = 0.0
    for k in range(int(round(T / model.opt.timestep))):
        if k % every == 0:
            data.ctrl[:] = (
                rng.uniform(lo, hi)
                if full_range
                else np.clip(ctrl0 + rng.uniform(-amplitude, amplitude, model.nu), lo, hi)
            )
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        gap = max(
            gap, float(np.linalg.norm(data.site_xpos[tips] - data.site_xpos[balls], axis=1).max())
        )
    return {
        "gap": gap if np.isfinite(gap) else float("inf"),
        "warnings": int(sum(w.number for w in data.warning)),
    }


def measure(folder: Path, seeds: int = 5) -> str:
    """The markdown table of what a bare load gives, for every scene of :data:`SCENES`.

    MuJoCo's warning messages are silenced meanwhile (they would go to stderr and to
    MUJOCO_LOG.TXT in the working folder); the table counts them from ``data.warning``.
    """
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        return _measure(folder, seeds)
    finally:
        mujoco.set_mju_user_warning(previous)


def _measure(folder: Path, seeds: int) -> str:
    rows = [
        (
            "| scene | accel error bare vs load() (median / max, 200 states) | 1 s home +/-50 N: "
            "max loop gap, warnings | 1 s random over ctrl range: max loop gap, warnings | "
            "same through load() (+/-50 N; range) |"
        ),
        "|---|---|---|---|---|",
    ]
    for name in SCENES:
        path = folder / name
        err = accel_errors(path)
        bare = mujoco.MjModel.from_xml_path(str(path))
        good = loader.load(path)
        cells = []
        for model in (bare, good):
            for full in (False, True):
                rs = [rollout(model, full_range=full, seed=s) for s in range(seeds)]
                cells.append((max(r["gap"] for r in rs), sum(r["warnings"] for r in rs)))
        rows.append(
            f"| `{name}` | {np.median(err):.2g} / {err.max():.2g} | "
            f"{cells[0][0]:.2g} m, {cells[0][1]} | {cells[1][0]:.2g} m, {cells[1][1]} | "
            f"{cells[2][0]:.2g} m, {cells[2][1]}; {cells[3][0]:.2g} m, {cells[3][1]} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=loader.MODEL_DIR,
        help="model folder to write the mechanism files and assets/ into (default: %(default)s)",
    )
    parser.add_argument(
        "--measure",
        action="store_true",
        help="only print the bare-load table of every shipped scene (5 seeds)",
    )
    args = parser.parse_args(argv)
    if args.measure:
        print(measure(args.out))
        return 0
    assets = args.out / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    for name, blob in builder.visual_meshes().items():
        _write(assets / name, blob)
        print(f"wrote {assets / name} ({len(blob)} bytes)")
    for name in builder.MODEL_FILES:
        xml = builder.model_xml(name)
        _write(args.out / name, xml.encode())
        print(f"wrote {args.out / name} ({len(xml)} chars)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
