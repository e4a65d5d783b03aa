"""Benchmark the dynamics with legs against the paper's massless-leg model.

Prints (and with ``--out`` writes ``bench_legs.csv``) the time per call of
``dynamics.reduced_model`` on a batch of states and on one state, and of the fast single-state
``TaskModel.terms`` (what the controllers and the analytic plant call), for ``Params()`` and
``Params(legs=LegParams())``, and the ratio. Timings on the shared 2-core machines are noisy
(best of 5 repetitions).

Usage: ``python validate/bench_legs.py [--batch 1000] [--out DIR]``
"""

from __future__ import annotations

import argparse
import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from benchlib import per_call


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000, help="states per batched call")
    ap.add_argument("--out", type=Path, default=None, help="directory for bench_legs.csv")
    args = ap.parse_args(argv)

    from rps3_mj import LegParams, Params
    from rps3_mj.model import dynamics, kinematics
    from rps3_mj.model.task_dynamics import TaskModel

    rng = np.random.default_rng(0)
    n = args.batch
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.45, 0.7, n)]
    )
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (n, 3))
    rows = []
    for label, p in (("massless", Params()), ("legs", Params(legs=LegParams()))):
        q, qd = kinematics.full_pose_rates(x, xd, p)
        S = kinematics.leg_rates(q, qd, p)
        tm = TaskModel(p)
        rows.append(
            {
                "model": label,
                f"reduced_model_batch{n}_ms": 1e3
                * per_call(lambda q=q, S=S, p=p: dynamics.reduced_model(q, S, p), 3, repeat=5),
                "reduced_model_single_us": 1e6
                * per_call(lambda q=q, S=S, p=p: dynamics.reduced_model(q[0], S[0], p), 100),
                "TaskModel_terms_us": 1e6 * per_call(lambda tm=tm: tm.terms(x[0], xd[0]), 500),
            }
        )
    keys = [k for k in rows[0] if k != "model"]
    rows.append({"model": "ratio legs/massless", **{k: rows[1][k] / rows[0][k] for k in keys}})
    print(f"{'':22}" + "".join(f"{k:>28}" for k in keys))
    for r in rows:
        print(f"{r['model']:22}" + "".join(f"{r[k]:28.3f}" for k in keys))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / "bench_legs.csv"
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=["model", *keys])
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
