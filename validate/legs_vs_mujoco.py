"""The extended (legged) analytic model against MuJoCo built from the same Params.

For each leg mass, random states (q, S, F) over the test workspace (tilts up to 0.4 rad,
Zc 0.4-0.8 m, |S| <= 0.5 m/s, F in [-200, 800] N) on a platform with Ixx != Iyy; compares
``dynamics.forward_dynamics`` with ``mj_forward`` (loops stiffened, leg gravity on), with the
rigid solve from MuJoCo's own M, bias forces and loop Jacobians, and ``inverse_dynamics`` with
``mj_inverse``; and, as the contrast, the paper's massless-leg model against the same MuJoCo.

    python validate/legs_vs_mujoco.py --out docs/leg_mass [--states 200]

Writes ``legs_vs_mujoco.md`` and ``legs_vs_mujoco.csv`` (temporary name, then renamed).
"""

from __future__ import annotations

import argparse
import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

#: Ixx != Iyy (conventions: errors in the (Ixx - Iyy) terms are invisible otherwise)
BASE = dict(R=0.45, r=0.25, m_p=30.0, Ixx=3.0, Iyy=6.0, Izz=8.0)


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def compare(mass: float, n: int, seed: int) -> dict[str, np.ndarray]:
    import mujoco

    from rps3_mj import LegParams, Params
    from rps3_mj.mj import analysis, builder
    from rps3_mj.model import dynamics, kinematics

    p = Params(**BASE, legs=LegParams().with_mass(mass))
    m = builder.build(p, visual=False)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0.4, 0.8, n)]
    )
    out: dict[str, list[float]] = {k: [] for k in ("forward", "rigid", "inverse", "massless")}

    def rel(u, v):
        return float(np.linalg.norm(u - v) / np.linalg.norm(v))

    for xk in x:
        q = kinematics.full_pose(xk, p)
        S = rng.uniform(-0.5, 0.5, 3)
        F = rng.uniform(-200.0, 800.0, 3)
        a = dynamics.forward_dynamics(q, S, F, p)
        a_mj = analysis.slide_accelerations(m, d, q, S, F, params=p)
        out["forward"].append(rel(a_mj, a))
        out["rigid"].append(rel(analysis.rigid_slide_accelerations(m, d, q, S, F, params=p), a))
        out["inverse"].append(rel(analysis.inverse_leg_forces(m, d, q, S, a, params=p)[0], F))
        out["massless"].append(rel(dynamics.forward_dynamics(q, S, F, p.replace(legs=None)), a_mj))
    return {k: np.array(v) for k, v in out.items()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--masses", type=float, nargs="+", default=[0.1, 1.0, 2.1063101582623336, 3.0])
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, mass in enumerate(args.masses):
        e = compare(mass, args.states, seed=100 + k)
        rows.append(
            {
                "leg_mass_kg": mass,
                "states": args.states,
                **{f"{key}_max": float(v.max()) for key, v in e.items()},
                **{f"{key}_median": float(np.median(v)) for key, v in e.items()},
            }
        )
        print(
            f"{mass:6.3f} kg: mj_forward max {e['forward'].max():.2e} (median "
            f"{np.median(e['forward']):.2e}), rigid {e['rigid'].max():.2e}, mj_inverse "
            f"{e['inverse'].max():.2e}; massless model {np.median(e['massless']):.2e}",
            flush=True,
        )
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    _write(args.out / "legs_vs_mujoco.csv", buf.getvalue())
    md = [
        (
            "Extended analytic model (`Params(legs=LegParams().with_mass(m))`) vs MuJoCo "
            "(`mjmodel.build` of the same Params: physical legs, leg gravity on, loops stiffened), "
            f"{args.states} random states per mass, platform {BASE}. Relative errors "
            "|a - a_ref| / |a_ref| of the leg accelerations (forces for mj_inverse)."
        ),
        "",
        (
            "| leg mass (kg) | mj_forward max (median) | rigid solve from MuJoCo's M, J max | "
            "mj_inverse forces max | paper's massless model vs MuJoCo, median (max) |"
        ),
        "|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['leg_mass_kg']:.3g} | {r['forward_max']:.1e} ({r['forward_median']:.1e}) "
            f"| {r['rigid_max']:.1e} | {r['inverse_max']:.1e} | "
            f"{r['massless_median']:.1e} ({r['massless_max']:.1e}) |"
        )
    _write(args.out / "legs_vs_mujoco.md", "\n".join(md) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
