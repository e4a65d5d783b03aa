"""The one result type of both plants, its metrics, and its `.npz` / CSV files.

Samples are taken at the control instants t_k = k * control_dt: the state measured there, the
reference, the controller's internals and the force applied over [t_k, t_k+1). Units: SI,
radians; x = (phi, theta, Zc) as everywhere in the package.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Result", "Metrics", "metrics", "ARRAY_FIELDS"]

#: Array fields of :class:`Result`, in file order, with their per-sample width.
ARRAY_FIELDS = {"t": 1, "x": 3, "xd": 3, "x_ref": 3, "xd_ref": 3, "e": 3, "e_dot": 3,
                "F": 3, "disturbance": 3, "s": 3, "xdd_star": 3, "S_dot_star": 3, "l": 3,
                "loop_violation": 1}
_AXES = ("phi", "theta", "Zc")


@dataclass(frozen=True)
class Result:
    """A simulated run (N samples).

    Attributes:
        t: (N,) sample times (s).
        x, xd: (N, 3) true platform state [phi, theta (rad), Zc (m)] and rates.
        x_ref, xd_ref: (N, 3) reference and its rates.
        e, e_dot: (N, 3) tracking error ``x - x_ref`` and its rate.
        F: (N, 3) actuator leg forces applied (N), after the plant's force limit.
        disturbance: (N, 3) leg-force disturbance d (N); the legs receive ``F + d``.
        s: (N, 3) SMC sliding variables (NaN for FL).
        xdd_star: (N, 3) commanded task accelerations; S_dot_star: (N, 3) commanded leg
            accelerations (m/s^2).
        l: (N, 3) leg lengths (m).
        loop_violation: (N,) largest loop-closure gap (m); NaN on the analytic plant.
        metadata: JSON-serialisable dict (scenario, controller, gains, plant, params, steps).
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    xd: NDArray[np.float64]
    x_ref: NDArray[np.float64]
    xd_ref: NDArray[np.float64]
    e: NDArray[np.float64]
    e_dot: NDArray[np.float64]
    F: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    s: NDArray[np.float64]
    xdd_star: NDArray[np.float64]
    S_dot_star: NDArray[np.float64]
    l: NDArray[np.float64]
    loop_violation: NDArray[np.float64]
    metadata: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None
        for name, width in ARRAY_FIELDS.items():
            a = np.asarray(getattr(self, name), dtype=float)
            shape = (a.shape[0],) if width == 1 else (a.shape[0], width)
            if a.ndim == 0 or a.shape != shape:
                want = "(N,)" if width == 1 else f"(N, {width})"
                raise ValueError(f"Result.{name} must have shape {want}, got {a.shape}")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(f"Result.{name} has {a.shape[0]} samples, t has {n}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def label(self) -> str:
        """Short label ``"<controller> (<plant>)"`` for legends."""
        return f"{self.metadata.get('controller', '?').upper()} ({self.metadata.get('plant', '?')})"

    # ---------------------------------------------------------------------------------------
    # files
    # ---------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (arrays + metadata JSON) and ``<path>.csv`` (one row a sample).

        Args:
            path: file path without (or with) the ``.npz`` suffix; parent directories are
                created.

        Returns:
            The two paths written.
        """
        base = Path(path)
        if base.suffix in (".npz", ".csv"):
            base = base.with_suffix("")
        base.parent.mkdir(parents=True, exist_ok=True)
        npz = base.with_suffix(".npz")
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS}
        np.savez_compressed(npz, metadata=np.array(json.dumps(self.metadata)), **arrays)
        csv = base.with_suffix(".csv")
        cols, header = [], []
        for name, width in ARRAY_FIELDS.items():
            a = getattr(self, name)
            if width == 1:
                cols.append(a[:, None])
                header.append(name)
            else:
                cols.append(a)
                names = _AXES if name in ("x", "xd", "x_ref", "xd_ref", "e", "e_dot", "s",
                                          "xdd_star") else ("1", "2", "3")
                header += [f"{name}_{k}" for k in names]
        with open(csv, "w", encoding="utf-8") as fh:
            fh.write("# " + json.dumps(self.metadata) + "\n")
            fh.write(",".join(header) + "\n")
            np.savetxt(fh, np.concatenate(cols, axis=1), delimiter=",", fmt="%.10g")
        return npz, csv

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Result":
        """Read a result written by :meth:`save` (the ``.npz``; the suffix may be omitted)."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        with np.load(p, allow_pickle=False) as z:
            kwargs = {name: z[name] for name in ARRAY_FIELDS}
            meta = json.loads(str(z["metadata"]))
        return cls(metadata=meta, **kwargs)


@dataclass(frozen=True)
class Metrics:
    """Summary numbers of one run, per axis (phi, theta, Zc).

    Attributes:
        rms: (3,) RMS error over the whole run (rad, rad, m).
        rms_steady: (3,) RMS error over the final ``steady_fraction`` of the run.
        peak_steady: (3,) largest |error| over that final part.
        reaching_time: (3,) first time after which |e| stays within the band (s); inf if
            the run ends outside it.
        peak_force: largest |F_i| over the run (N).
        band: (3,) the band used.
    """

    rms: NDArray[np.float64]
    rms_steady: NDArray[np.float64]
    peak_steady: NDArray[np.float64]
    reaching_time: NDArray[np.float64]
    peak_force: float
    band: NDArray[np.float64]

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in dataclasses.asdict(self).items()}


def reaching_time(t: ArrayLike, e: ArrayLike, band: ArrayLike) -> NDArray[np.float64]:
    """(3,) first time after which ``|e| <= band`` holds to the end (inf if the last sample
    is outside)."""
    t = np.asarray(t, dtype=float)
    out_of_band = np.abs(np.asarray(e, dtype=float)) > np.asarray(band, dtype=float)
    res = np.empty(out_of_band.shape[1])
    for k in range(out_of_band.shape[1]):
        idx = np.flatnonzero(out_of_band[:, k])
        if idx.size == 0:
            res[k] = t[0]
        elif idx[-1] == len(t) - 1:
            res[k] = math.inf
        else:
            res[k] = t[idx[-1] + 1]
    return res


def metrics(result: Result, band: ArrayLike, *, steady_fraction: float = 0.5) -> Metrics:
    """Metrics of a run; ``band`` (3,) defines the reaching time (rad, rad, m)."""
    if not 0.0 < steady_fraction <= 1.0:
        raise ValueError(f"steady_fraction must be in (0, 1], got {steady_fraction!r}")
    e = result.e
    t = result.t
    steady = t >= t[0] + (1.0 - steady_fraction) * (t[-1] - t[0])
    return Metrics(rms=np.sqrt(np.mean(e**2, axis=0)),
                   rms_steady=np.sqrt(np.mean(e[steady] ** 2, axis=0)),
                   peak_steady=np.max(np.abs(e[steady]), axis=0),
                   reaching_time=reaching_time(t, e, band),
                   peak_force=float(np.max(np.abs(result.F))),
                   band=np.asarray(band, dtype=float))
