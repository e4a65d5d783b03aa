"""Measure the analytic model's independent checks and print the errors reached.

Usage: python validate/analytic_checks.py [--n 500] [--seed 0] [--out DIR]

Prints one line per check (worst case over random workspace states, both the paper's
parameters and a variant with Ixx != Iyy) and, with --out, writes them to analytic_checks.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rps3_mj import Params
from rps3_mj.model import dynamics as D
from rps3_mj.model import kinematics as K

PARAM_SETS = {
    "paper": Params(),
    "asym": Params(R=0.45, r=0.25, m_p=30.0, Ixx=3.0, Iyy=6.0, Izz=8.0),
}


def _tasks(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0.4, 0.8, n)]
    )


def measure(p: Params, n: int, rng: np.random.Generator) -> dict[str, float]:
    x = _tasks(rng, n)
    xd = rng.uniform(-1, 1, (n, 3)) * [1, 1, 0.3]
    xdd = rng.uniform(-3, 3, (n, 3)) * [1, 1, 0.3]
    q, qd, qdd = K.full_pose_accelerations(x, xd, xdd, p)
    W = K.leg_jacobian(q, p)
    N = K.natural_complement(q, p)
    A = K.constraint_jacobian(q, p)
    S = K.leg_rates(q, qd, p)
    Sd = K.leg_accelerations(q, qd, qdd, p)
    out: dict[str, float] = {}
    out["constraint residual of full_pose (m)"] = float(np.abs(K.constraint_residual(q, p)).max())
    out["N^T W^T - I"] = float(
        np.abs(np.swapaxes(N, -1, -2) @ np.swapaxes(W, -1, -2) - np.eye(3)).max()
    )
    out["A N"] = float(np.abs(A @ N).max())
    out["N S - q_dot"] = float(np.abs((N @ S[..., None])[..., 0] - qd).max())
    h = 1e-6
    Wfd = np.stack(
        [
            (
                np.linalg.norm(K.leg_vectors(q + h * e, p), axis=-1)
                - np.linalg.norm(K.leg_vectors(q - h * e, p), axis=-1)
            )
            / (2 * h)
            for e in np.eye(6)
        ],
        axis=-1,
    )
    out["W vs central difference (h=1e-6)"] = float(np.abs(W - Wfd).max())
    qdd2 = D.pose_accelerations(q, S, Sd, p)
    out["N S' + N_dot S - q''"] = float(np.abs(qdd2 - qdd).max())
    l = K.leg_lengths(q, p)
    q_fk = K.forward_kinematics(l, p)
    out["FK(IK(x)) - q"] = float(np.abs(q_fk - q).max())
    F = rng.uniform(-500, 1500, (n, 3))
    Sdot = D.forward_dynamics(q, S, F, p)
    out["inverse(forward(F)) - F (N)"] = float(np.abs(D.inverse_dynamics(q, S, Sdot, p) - F).max())
    Mt, _ = D.reduced_model(q, S, p)
    out["min eigenvalue of M~ (kg)"] = float(np.linalg.eigvalsh(Mt).min())
    out["max cond(J^-1), angles scaled by r"] = float(
        np.linalg.cond(np.concatenate([W, A], axis=-2) / [1, 1, 1, p.r, p.r, p.r]).max()
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    report = {name: measure(p, args.n, rng) for name, p in PARAM_SETS.items()}
    keys = list(next(iter(report.values())))
    print(f"{'check':45s} " + " ".join(f"{k:>12s}" for k in report))
    for k in keys:
        print(f"{k:45s} " + " ".join(f"{report[n][k]:12.3g}" for n in report))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "analytic_checks.json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
