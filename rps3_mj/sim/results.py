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
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.files import atomic_path, dumps_strict

__all__ = ["Result", "Metrics", "metrics", "ARRAY_FIELDS", "CSV_COLUMNS"]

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
    def save(self, path: str | os.PathLike[str], *, overwrite: bool = True) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (arrays + metadata JSON) and ``<path>.csv`` (one row a sample).

        Both are written to a temporary name in the same folder and renamed when complete
        (:func:`rps3_mj.files.atomic_path`): an interrupted save leaves no partial file under
        either name. Units (both files): SI and radians, as the attributes above; the CSV
        column names carry them (:data:`CSV_COLUMNS`, e.g. ``phi_rad``, ``F1_N``). The metadata
        is strict JSON: a value that is not a finite number (NaN, Infinity) is written as
        ``null`` (:func:`rps3_mj.files.json_ready`).

        Args:
            path: file path without (or with) the ``.npz``/``.csv`` suffix; parent directories
                are created.
            overwrite: replace existing files (default); ``False`` raises ``FileExistsError``
                instead and writes neither file if the ``.npz`` exists.

        Returns:
            The two paths written.
        """
        base = Path(path)
        if base.suffix in (".npz", ".csv"):
            base = base.with_suffix("")
        npz = base.with_name(base.name + ".npz")
        csv = base.with_name(base.name + ".csv")
        if not overwrite:
            taken = [p for p in (npz, csv) if p.exists()]
            if taken:
                raise FileExistsError(f"{taken[0]} already exists; not replaced")
        meta_json = dumps_strict(self.metadata)
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS}
        with atomic_path(npz, overwrite=overwrite) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, metadata=np.array(meta_json), **arrays)
        cols = [getattr(self, name).reshape(len(self), -1) for name in ARRAY_FIELDS]
        with atomic_path(csv, overwrite=overwrite) as tmp:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write("# " + meta_json + "\n")
                fh.write(",".join(CSV_COLUMNS) + "\n")
                np.savetxt(fh, np.concatenate(cols, axis=1), delimiter=",", fmt="%.10g")
        return npz, csv

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Result":
        """Read a result written by :meth:`save` (the ``.npz``; the suffix may be omitted).

        Metadata values written as ``null`` (not a finite number) come back as ``None``.

        Raises:
            FileNotFoundError: no such file; IsADirectoryError: ``path`` is a folder.
            ValueError: the file is not an rps3 result (a CSV export, empty, truncated, not a
                zip archive, or arrays/metadata missing or malformed); the message names the
                file and what is wrong with it.
        """
        p = Path(path)
        if p.suffix.lower() == ".csv":
            raise ValueError(f"{p}: a CSV export is not read back; give the .npz result "
                             f"({p.with_suffix('.npz').name})")
        if not p.exists() and p.suffix != ".npz" and p.with_name(p.name + ".npz").exists():
            p = p.with_name(p.name + ".npz")
        if p.is_dir():
            raise IsADirectoryError(f"{p} is a directory, not an rps3 result (.npz file)")
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file")
        if p.stat().st_size == 0:
            raise ValueError(f"{p}: empty file, not an rps3 result")
        if not zipfile.is_zipfile(p):
            raise ValueError(f"{p}: not an rps3 result (not an .npz/zip archive; truncated or "
                             f"another format)")
        try:
            with np.load(p, allow_pickle=False) as z:
                missing = [k for k in (*ARRAY_FIELDS, "metadata") if k not in z.files]
                if missing:
                    raise _NotAResult(f"missing field(s) {', '.join(missing)}")
                kwargs = {name: z[name] for name in ARRAY_FIELDS}
                meta_text = str(z["metadata"])
        except _NotAResult as exc:
            raise ValueError(f"{p}: not an rps3 result: {exc}") from None
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise ValueError(f"{p}: damaged or not an rps3 result ({type(exc).__name__}: "
                             f"{exc})") from None
        try:
            meta = json.loads(meta_text)
        except ValueError as exc:
            raise ValueError(f"{p}: not an rps3 result: metadata is not JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ValueError(f"{p}: not an rps3 result: metadata is not a JSON object")
        try:
            return cls(metadata=meta, **kwargs)
        except ValueError as exc:
            raise ValueError(f"{p}: not an rps3 result: {exc}") from None


class _NotAResult(Exception):
    """Internal: an archive that lacks the fields of a :class:`Result`."""


def _csv_columns() -> tuple[str, ...]:
    axes = {"x": ("phi_rad", "theta_rad", "Zc_m"),
            "xd": ("phi_dot_rad_per_s", "theta_dot_rad_per_s", "Zc_dot_m_per_s"),
            "x_ref": ("phi_ref_rad", "theta_ref_rad", "Zc_ref_m"),
            "xd_ref": ("phi_ref_dot_rad_per_s", "theta_ref_dot_rad_per_s", "Zc_ref_dot_m_per_s"),
            "e": ("e_phi_rad", "e_theta_rad", "e_Zc_m"),
            "e_dot": ("e_phi_dot_rad_per_s", "e_theta_dot_rad_per_s", "e_Zc_dot_m_per_s"),
            "F": ("F1_N", "F2_N", "F3_N"),
            "disturbance": ("d1_N", "d2_N", "d3_N"),
            "s": ("s_phi_rad_per_s", "s_theta_rad_per_s", "s_Zc_m_per_s"),
            "xdd_star": ("phi_ddot_star_rad_per_s2", "theta_ddot_star_rad_per_s2",
                         "Zc_ddot_star_m_per_s2"),
            "S_dot_star": ("S1_dot_star_m_per_s2", "S2_dot_star_m_per_s2",
                           "S3_dot_star_m_per_s2"),
            "l": ("l1_m", "l2_m", "l3_m"),
            "t": ("t_s",), "loop_violation": ("loop_violation_m",)}
    cols: list[str] = []
    for name, width in ARRAY_FIELDS.items():
        names = axes[name]
        if len(names) != width:  # pragma: no cover - a new field without CSV names
            raise AssertionError(f"CSV column names of {name!r} missing")
        cols += names
    return tuple(cols)


#: CSV column names of :meth:`Result.save`, with units (SI, radians; ``_per_s`` = "/s").
CSV_COLUMNS: tuple[str, ...] = _csv_columns()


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
