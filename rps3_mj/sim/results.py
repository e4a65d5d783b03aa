"""The one result type of both plants, its metrics, and its `.npz` / CSV files.

Samples are taken at the control instants t_k = k * control_dt: the state measured there, the
reference, the controller's internals and the force applied over [t_k, t_k+1). Units: SI,
radians; x = (phi, theta, Zc) as everywhere in the package.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.files import atomic_path, dumps_strict, read_csv
from rps3_mj.sim import effort

__all__ = [
    "ARRAY_FIELDS",
    "CSV_COLUMNS",
    "FINAL_FRACTION",
    "STEADY_FRACTION",
    "Metrics",
    "Result",
    "metrics",
    "reaching_time",
    "result_files",
    "software_versions",
]

#: Array fields of :class:`Result`, in file order, with their per-sample width.
ARRAY_FIELDS = {
    "t": 1,
    "x": 3,
    "xd": 3,
    "x_ref": 3,
    "xd_ref": 3,
    "e": 3,
    "e_dot": 3,
    "F": 3,
    "disturbance": 3,
    "s": 3,
    "xdd_star": 3,
    "S_dot_star": 3,
    "l": 3,
    "loop_violation": 1,
}


def software_versions() -> dict[str, str]:
    """The versions a result was computed with, recorded in every result's metadata
    (``metadata["versions"]``): this package, MuJoCo (the models were validated with 4.0.x; the
    measured agreement depends on its solver), numpy and numba (the kernels' compiler).
    A fresh dict each call; the look-ups are made once per process, from the installed
    distributions' metadata: a run on the analytic plant never loads MuJoCo's library."""
    return dict(_versions())


@functools.cache
def _versions() -> tuple[tuple[str, str], ...]:
    import importlib.metadata

    import rps3_mj

    return (
        ("rps3_mj", rps3_mj.__version__),
        ("mujoco", importlib.metadata.version("mujoco")),
        ("numpy", np.__version__),
        ("numba", importlib.metadata.version("numba")),
    )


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
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)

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
    def save(
        self, path: str | os.PathLike[str], *, overwrite: bool = True
    ) -> tuple[Path, Path, Path]:
        """Write ``<path>.npz`` (arrays + metadata JSON), ``<path>.csv`` (one row a sample) and
        ``<path>.json`` (the metadata: the CSV's sidecar).

        The CSV begins with its header line (:data:`CSV_COLUMNS`), so ``pandas.read_csv``,
        ``csv.reader`` and spreadsheets read it with no options; the metadata is in the sidecar
        and in the npz (:func:`rps3_mj.files.read_csv` reads the table with its metadata, also
        in the old layout with a leading ``# {json}`` line). Every file is written to a
        temporary name in the same folder and renamed when complete
        (:func:`rps3_mj.files.atomic_path`): an interrupted save leaves no partial file under
        any of the names. Units: SI and radians, as the attributes above; the CSV column names
        carry them (e.g. ``phi_rad``, ``F1_N``). The metadata is strict JSON: a value that is
        not a finite number (NaN, Infinity) is written as ``null``
        (:func:`rps3_mj.files.json_ready`).

        Args:
            path: file path without (or with) the ``.npz``/``.csv`` suffix; parent directories
                are created.
            overwrite: replace existing files (default); ``False`` raises ``FileExistsError``
                instead and writes none of the files if any of them exists.

        Returns:
            The three paths written (npz, csv, json), as :func:`result_files`.
        """
        npz, csv, side = result_files(path)
        if not overwrite:
            taken = [p for p in (npz, csv, side) if p.exists()]
            if taken:
                raise FileExistsError(f"{taken[0]} already exists; not replaced")
        meta_json = dumps_strict(self.metadata)
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS}
        with atomic_path(npz, overwrite=overwrite) as tmp:
            with open(tmp, "wb") as fh:
                _savez_deflated(fh, {"metadata": np.array(meta_json), **arrays})
        cols = [getattr(self, name).reshape(len(self), -1) for name in ARRAY_FIELDS]
        with atomic_path(csv, overwrite=overwrite) as tmp:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(",".join(CSV_COLUMNS) + "\n")
                np.savetxt(fh, np.concatenate(cols, axis=1), delimiter=",", fmt="%.10g")
        with atomic_path(side, overwrite=overwrite) as tmp:
            tmp.write_text(dumps_strict(self.metadata, indent=1) + "\n", encoding="utf-8")
        return npz, csv, side

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> Result:
        """Read a result's CSV export (either layout, :func:`rps3_mj.files.read_csv`); the
        metadata comes from its sidecar or its old ``# {json}`` line (``{}`` if neither).
        Values carry the CSV's 10 significant digits; the ``.npz`` (:meth:`load`) is exact.

        Raises:
            ValueError: a column of :data:`CSV_COLUMNS` missing, or a cell that is not a
                number; the message names the file.
        """
        table = read_csv(path)
        missing = [c for c in CSV_COLUMNS if c not in table.header]
        if missing:
            raise ValueError(f"{path}: not an rps3 result CSV: missing column(s) {missing[:3]}")
        try:
            data = np.array(table.rows, dtype=float).reshape(len(table.rows), len(table.header))
        except ValueError as exc:
            raise ValueError(f"{path}: not an rps3 result CSV ({exc})") from None
        fields, k = {}, 0
        for name, width in ARRAY_FIELDS.items():
            idx = [table.header.index(c) for c in CSV_COLUMNS[k : k + width]]
            fields[name] = data[:, idx[0]] if width == 1 else data[:, idx]
            k += width
        return cls(metadata=table.metadata or {}, **fields)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Result:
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
            raise ValueError(
                f"{p}: a CSV export is not read back; give the .npz result "
                f"({p.with_suffix('.npz').name})"
            )
        if not p.exists() and p.suffix != ".npz" and p.with_name(p.name + ".npz").exists():
            p = p.with_name(p.name + ".npz")
        if p.is_dir():
            raise IsADirectoryError(f"{p} is a directory, not an rps3 result (.npz file)")
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file")
        if p.stat().st_size == 0:
            raise ValueError(f"{p}: empty file, not an rps3 result")
        if not zipfile.is_zipfile(p):
            raise ValueError(
                f"{p}: not an rps3 result (not an .npz/zip archive; truncated or another format)"
            )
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
            raise ValueError(
                f"{p}: damaged or not an rps3 result ({type(exc).__name__}: {exc})"
            ) from None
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


#: zlib level of the .npz members: 1 deflates a result's float columns as well as numpy's
#: default 6 (2.11 MB either way for the 10 s nominal run) in half the time (0.24 vs 0.47 s).
NPZ_COMPRESSLEVEL = 1


def _savez_deflated(fh: Any, arrays: dict[str, NDArray[Any]]) -> None:
    """``np.savez_compressed(fh, **arrays)`` with zlib level :data:`NPZ_COMPRESSLEVEL`: the
    same archive layout (one deflated ``<name>.npy`` member per array, read by ``np.load``)."""
    from numpy.lib import format as npy_format

    with zipfile.ZipFile(
        fh,
        mode="w",
        compression=zipfile.ZIP_DEFLATED,
        compresslevel=NPZ_COMPRESSLEVEL,
        allowZip64=True,
    ) as zf:
        for name, value in arrays.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                npy_format.write_array(member, np.asanyarray(value), allow_pickle=False)


class _NotAResult(Exception):
    """Internal: an archive that lacks the fields of a :class:`Result`."""


def _csv_columns() -> tuple[str, ...]:
    axes = {
        "x": ("phi_rad", "theta_rad", "Zc_m"),
        "xd": ("phi_dot_rad_per_s", "theta_dot_rad_per_s", "Zc_dot_m_per_s"),
        "x_ref": ("phi_ref_rad", "theta_ref_rad", "Zc_ref_m"),
        "xd_ref": ("phi_ref_dot_rad_per_s", "theta_ref_dot_rad_per_s", "Zc_ref_dot_m_per_s"),
        "e": ("e_phi_rad", "e_theta_rad", "e_Zc_m"),
        "e_dot": ("e_phi_dot_rad_per_s", "e_theta_dot_rad_per_s", "e_Zc_dot_m_per_s"),
        "F": ("F1_N", "F2_N", "F3_N"),
        "disturbance": ("d1_N", "d2_N", "d3_N"),
        "s": ("s_phi_rad_per_s", "s_theta_rad_per_s", "s_Zc_m_per_s"),
        "xdd_star": (
            "phi_ddot_star_rad_per_s2",
            "theta_ddot_star_rad_per_s2",
            "Zc_ddot_star_m_per_s2",
        ),
        "S_dot_star": ("S1_dot_star_m_per_s2", "S2_dot_star_m_per_s2", "S3_dot_star_m_per_s2"),
        "l": ("l1_m", "l2_m", "l3_m"),
        "t": ("t_s",),
        "loop_violation": ("loop_violation_m",),
    }
    cols: list[str] = []
    for name, width in ARRAY_FIELDS.items():
        names = axes[name]
        if len(names) != width:  # pragma: no cover - a new field without CSV names
            raise AssertionError(f"CSV column names of {name!r} missing")
        cols += names
    return tuple(cols)


def result_files(path: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """The files :meth:`Result.save` writes for ``path``: ``(<path>.npz, <path>.csv,
    <path>.json)``; a ``.npz``/``.csv`` suffix of ``path`` is dropped first, any other dot is
    kept (``run.v2`` -> ``run.v2.npz``)."""
    base = Path(path)
    if base.suffix in (".npz", ".csv"):
        base = base.with_suffix("")
    return tuple(base.with_name(base.name + ext) for ext in (".npz", ".csv", ".json"))  # type: ignore[return-value]


#: CSV column names of :meth:`Result.save`, with units (SI, radians; ``_per_s`` = "/s").
CSV_COLUMNS: tuple[str, ...] = _csv_columns()


#: Default windows of :func:`metrics`, as fractions of the run's duration.
STEADY_FRACTION = 0.5
FINAL_FRACTION = 0.2


def _nan3() -> NDArray[np.float64]:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class Metrics:
    """Summary numbers of one run, per axis x = (phi, theta, Zc), on the TRUE state.

    Windows (see :func:`metrics`): the *steady* window is the last ``steady_fraction`` of the
    run's duration (default 1/2: t >= 5 s of a 10 s run), the *final* window the last
    ``final_fraction`` (default 1/5, the last 2 s).

    Attributes:
        rms: (3,) RMS error over the whole run (rad, rad, m).
        rms_steady: (3,) RMS error over the steady window.
        peak_steady: (3,) largest ``|error|`` over the steady window.
        reaching_time: (3,) first time after which ``|e|`` stays within the band (s); inf if
            the run ends outside it or diverged.
        peak_force: largest ``|F_i|`` over the run and the three legs (N).
        band: (3,) the reaching band used (rad, rad, m).
        steady_error: (3,) signed mean error over the final window (rad, rad, m): the offset a
            constant disturbance or a model error leaves.
        peak_force_time: when ``peak_force`` occurs (s).
        rms_force: RMS of F over the legs and samples (N).
        chattering: mean over the legs of the total variation of F_i per second over the
            steady window, ``mean_i sum_k |F_i(t_k+1) - F_i(t_k)| / T`` (N/s). A smooth force
            tracking the 0.5 Hz reference has a few tens of N/s; switching at the 1 kHz
            control rate gives ~1e6 N/s.
        tv_reaching: force total variation per second over the reaching phase, from the start
            to ``reach`` (N/s; NaN if the band is never reached). Definitions of this and the
            following effort measures, once: :mod:`rps3_mj.sim.effort`.
        hf_share: share of the force power above ``effort.HF_CUTOFF_HZ`` (20 Hz) in the steady
            window (1).
        force_squared_integral: ``sum_i integral F_i^2 dt`` over the run (N^2 s).
        actuator_energy: ``integral sum_i |F_i S_i| dt`` over the run (J), with the leg rates
            ``S`` taken as second-order differences of the recorded leg lengths (3e-5 relative
            to the exact leg rates on the nominal FL run).
        saturation_time: time any leg is at ``metadata["force_limit_N"]`` (s; 0 without one).
        status: the result's ``metadata["status"]`` (``"ok"`` or ``"diverged"``: then the
            numbers cover the samples up to the divergence).
        duration: simulated time covered (s).
        steady_start, final_start: start of the steady and the final window (s).
    """

    rms: NDArray[np.float64]
    rms_steady: NDArray[np.float64]
    peak_steady: NDArray[np.float64]
    reaching_time: NDArray[np.float64]
    peak_force: float
    band: NDArray[np.float64]
    steady_error: NDArray[np.float64] = dataclasses.field(default_factory=_nan3)
    peak_force_time: float = math.nan
    rms_force: float = math.nan
    chattering: float = math.nan
    tv_reaching: float = math.nan
    hf_share: float = math.nan
    force_squared_integral: float = math.nan
    actuator_energy: float = math.nan
    saturation_time: float = math.nan
    status: str = "ok"
    duration: float = math.nan
    steady_start: float = math.nan
    final_start: float = math.nan

    @property
    def reach(self) -> float:
        """Reaching time of the slowest axis (s)."""
        return float(np.max(self.reaching_time))

    @property
    def converged(self) -> bool:
        """The run finished, reached the band on every axis and stayed within it over the
        steady window."""
        return (
            self.status == "ok"
            and math.isfinite(self.reach)
            and bool(np.all(np.asarray(self.peak_steady) <= np.asarray(self.band)))
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (per-axis values as lists)."""
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in dataclasses.asdict(self).items()
        }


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


def _check_fraction(name: str, f: float) -> None:
    if not 0.0 < f <= 1.0:
        raise ValueError(f"{name} must be in (0, 1], got {f!r}")


def metrics(
    result: Result,
    band: ArrayLike,
    *,
    steady_fraction: float = STEADY_FRACTION,
    final_fraction: float = FINAL_FRACTION,
    duration: float | None = None,
) -> Metrics:
    """Metrics of a run (definitions in :class:`Metrics`).

    The windows are fractions of the run's *requested* duration ``T``, so a run that diverged
    early is judged on the same clock as a complete one: the steady window is
    ``t >= t_0 + (1 - steady_fraction) T``, the final window likewise (boundary samples
    included, 1e-12 s tolerance against the rounding of ``k * control_dt``).

    Args:
        result: the run.
        band: (3,) reaching band (rad, rad, m).
        steady_fraction, final_fraction: in (0, 1].
        duration: ``T`` (s); default ``metadata["requested_duration_s"]``, else
            ``metadata["duration_s"]`` (what :func:`rps3_mj.sim.loop.simulate` records), else
            the time the samples cover.

    Raises:
        ValueError: a fraction outside (0, 1], or a result with fewer than 2 samples.
    """
    _check_fraction("steady_fraction", steady_fraction)
    _check_fraction("final_fraction", final_fraction)
    if len(result) < 2:
        raise ValueError(f"result has {len(result)} samples; metrics need at least 2")
    t, e, F = result.t, result.e, result.F
    meta = result.metadata
    if duration is None:
        duration = meta.get("requested_duration_s", meta.get("duration_s", t[-1] - t[0]))
    T = float(duration)
    bnd = np.asarray(band, dtype=float)
    t_steady = float(t[0] + (1.0 - steady_fraction) * T)
    t_final = float(t[0] + (1.0 - final_fraction) * T)
    steady = t >= t_steady - 1e-12
    final = t >= t_final - 1e-12
    status = str(meta.get("status", "ok"))
    if np.count_nonzero(steady) >= 2:
        es, Fs, ts = e[steady], F[steady], t[steady]
        rms_s, peak_s = np.sqrt(np.mean(es**2, axis=0)), np.max(np.abs(es), axis=0)
        chat = effort.total_variation_rate(ts, Fs)
        hf = effort.high_frequency_share(ts, Fs)
    else:
        rms_s, peak_s, chat, hf = _nan3(), _nan3(), math.nan, math.nan
    ss = np.mean(e[final], axis=0) if np.count_nonzero(final) else _nan3()
    rt = reaching_time(t, e, bnd) if status == "ok" else np.full(3, np.inf)
    reach = float(np.max(rt))
    reaching = t <= reach + 1e-12
    tv_reach = (
        effort.total_variation_rate(t[reaching], F[reaching]) if math.isfinite(reach) else math.nan
    )
    # second-order differences need 3 samples (a run that diverged at its first period has 2)
    S = np.gradient(result.l, t, axis=0, edge_order=2 if t.size >= 3 else 1)
    limit = meta.get("force_limit_N")
    absF = np.abs(F)
    return Metrics(
        rms=np.sqrt(np.mean(e**2, axis=0)),
        rms_steady=rms_s,
        peak_steady=peak_s,
        reaching_time=rt,
        peak_force=float(np.max(absF)),
        band=bnd,
        steady_error=ss,
        peak_force_time=float(t[np.argmax(np.max(absF, axis=1))]),
        rms_force=float(np.sqrt(np.mean(F**2))),
        chattering=chat,
        tv_reaching=tv_reach,
        hf_share=hf,
        force_squared_integral=effort.force_squared_integral(t, F),
        actuator_energy=effort.actuator_energy(t, F, S),
        saturation_time=effort.saturation_time(t, F, None if limit is None else float(limit)),
        status=status,
        duration=float(t[-1] - t[0]),
        steady_start=t_steady,
        final_start=t_final,
    )
