"""The resumable, atomic chunk store of a study in its output folder ``DIR``.

Layout (every file written to a temporary name in the same folder, then renamed, so a
reader never sees half a file and a killed sweep leaves only whole chunks):

``DIR/spec.toml``         the spec as given (its text), for the user
``DIR/spec.json``         the parsed spec, its SHA-256 and the run count: identifies the study
``DIR/chunks/chunk-NNNNNN.json``  one finished chunk: its run ids and rows
``DIR/summary.csv``       all rows in run-id order (written when every chunk is done)
``DIR/timing.json``       wall time spent running the study, summed over its invocations

Opening a folder that holds another study (different digest) is refused; a folder that holds
files of ours without ``spec.json`` is refused too (we never overwrite files we did not
create). Leftover temporary files of a killed sweep (:data:`rps3_mj.files.TEMP_MARK` names, or
``.*.tmp-*`` of older versions: ours) are removed.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from rps3_mj.files import TEMP_MARK, atomic_path
from rps3_mj.studies.robustness.spec import StudySpec, canonical_json

__all__ = ["FORMAT_VERSION", "ChunkStore", "StoreError", "atomic_write", "format_value"]

FORMAT_VERSION = 1
_OURS = ("spec.toml", "spec.json", "summary.csv", "report.md", "chunks", "figures", "timing.json")


class StoreError(ValueError):
    """The output folder cannot be used (one line: which folder and why)."""


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``data`` (text: UTF-8, newlines as given) to ``path`` through
    :func:`rps3_mj.files.atomic_path`, synced to disk before the rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data if isinstance(data, bytes) else data.encode("utf-8"))
        fh.flush()
        os.fsync(fh.fileno())


def format_value(v: object) -> str:
    """A CSV cell: floats in their shortest exact form (``repr``), inf/nan spelled out."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    return str(v)


class ChunkStore:
    """The chunks of one study in ``root`` (see the module docstring).

    Args:
        root: the output folder (created if missing).
        spec: the study.

    Raises:
        StoreError: the folder holds another study or files of ours without a spec, or it is
            not writable (checked by writing the spec files before any run).
    """

    def __init__(self, root: str | os.PathLike[str], spec: StudySpec) -> None:
        self.root = Path(root)
        self.spec = spec
        self.chunk_dir = self.root / "chunks"
        try:
            self._open()
        except PermissionError as exc:
            raise StoreError(
                f"output folder {self.root} is not writable: {exc.strerror or exc}"
            ) from None
        except OSError as exc:
            raise StoreError(
                f"output folder {self.root} cannot be used: {exc.strerror or exc}"
            ) from None

    def _open(self) -> None:
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"output folder {self.root} is a file")
        self.root.mkdir(parents=True, exist_ok=True)
        meta_path = self.root / "spec.json"
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text(encoding="utf-8"))
                digest = meta["digest"]
            except (ValueError, KeyError, TypeError):
                raise StoreError(
                    f"{meta_path} is not a study spec written by rps3 sweep; use another --out"
                ) from None
            if digest != self.spec.digest:
                keys = _changed_keys(meta.get("spec", {}), self.spec.raw)
                raise StoreError(
                    f"{self.root} holds a different study (changed: "
                    f"{', '.join(keys) or 'spec'}); use a new --out folder or "
                    f"the original spec"
                )
            if meta.get("chunk", self.spec.chunk) != self.spec.chunk:
                raise StoreError(
                    f"{self.root} holds this study in chunks of {meta['chunk']} "
                    f"runs, not {self.spec.chunk}; resume it with "
                    f"StudySpec.with_chunk({meta['chunk']}) (run_study does)"
                )
        else:
            stray = [n for n in _OURS if (self.root / n).exists()]
            if stray:
                raise StoreError(
                    f"{self.root} has {stray[0]} but no spec.json: not a sweep "
                    f"folder of rps3; use another --out"
                )
        self.chunk_dir.mkdir(exist_ok=True)
        # .tmp-: the temporary names of earlier versions
        for pattern in (f".chunk-*.json{TEMP_MARK}*", ".chunk-*.json.tmp-*"):
            for tmp in self.chunk_dir.glob(pattern):
                tmp.unlink()  # ours, left by a killed sweep
        if not meta_path.exists():
            if self.spec.text:
                atomic_write(self.root / "spec.toml", self.spec.text)
            atomic_write(
                meta_path,
                json.dumps(
                    {
                        "format": FORMAT_VERSION,
                        "digest": self.spec.digest,
                        "n_runs": self.spec.n_runs,
                        "chunk": self.spec.chunk,
                        "spec": json.loads(canonical_json(self.spec.raw)),
                    },
                    indent=1,
                )
                + "\n",
            )
        elif not os.access(self.chunk_dir, os.W_OK):
            raise StoreError(f"output folder {self.chunk_dir} is not writable")

    @staticmethod
    def stored_chunk(root: str | os.PathLike[str], spec: StudySpec) -> int | None:
        """The chunk size a folder holds ``spec`` in (its ``spec.json``), or None when the
        folder does not hold this study (yet)."""
        try:
            meta = json.loads((Path(root) / "spec.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(meta, dict) or meta.get("digest") != spec.digest:
            return None
        chunk = meta.get("chunk")
        return (
            chunk if isinstance(chunk, int) and not isinstance(chunk, bool) and chunk > 0 else None
        )

    # ---------------------------------------------------------------------------------------
    def chunk_path(self, k: int) -> Path:
        return self.chunk_dir / f"chunk-{k:06d}.json"

    def done(self) -> set[int]:
        """Indices of the chunks already finished (whole, of this study)."""
        out = set()
        for k in range(self.spec.n_chunks):
            p = self.chunk_path(k)
            if p.exists() and self._valid(k, p):
                out.add(k)
        return out

    def _valid(self, k: int, p: Path) -> bool:
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return False
        return (
            data.get("digest") == self.spec.digest
            and data.get("run_ids") == list(self.spec.chunk_runs(k))
            and [r.get("run_id") for r in data.get("rows", [])] == data["run_ids"]
        )

    def write_chunk(self, k: int, rows: Sequence[dict]) -> None:
        """Store the rows of chunk k atomically."""
        ids = list(self.spec.chunk_runs(k))
        if [r["run_id"] for r in rows] != ids:
            raise ValueError(
                f"chunk {k}: rows for run ids {[r['run_id'] for r in rows]}, expected {ids}"
            )
        atomic_write(
            self.chunk_path(k),
            json.dumps(
                {"digest": self.spec.digest, "chunk": k, "run_ids": ids, "rows": list(rows)},
                default=_json_default,
            )
            + "\n",
        )

    def rows(self) -> list[dict]:
        """Every stored row, in run-id order."""
        out: list[dict] = []
        for k in sorted(self.done()):
            out += json.loads(self.chunk_path(k).read_text(encoding="utf-8"))["rows"]
        return out

    def add_wall_time(self, seconds: float, runs: int) -> float | None:
        """Add ``seconds`` of wall time spent running ``runs`` runs to ``timing.json`` and
        return the study's total (s) over every invocation; an invocation that ran nothing
        (a resume of a finished study) adds nothing and returns the total so far (None when
        the folder has no record, e.g. written by an older version)."""
        path = self.root / "timing.json"
        try:
            t = json.loads(path.read_text(encoding="utf-8"))
            total, done = float(t["wall_s"]), int(t["runs"])
        except (OSError, ValueError, KeyError, TypeError):
            if runs <= 0:
                return None
            total, done = 0.0, 0
        if runs > 0:
            total, done = total + float(seconds), done + int(runs)
            atomic_write(path, json.dumps({"wall_s": total, "runs": done}) + "\n")
        return total

    def write_summary(self, rows: Iterable[dict] | None = None) -> Path:
        """Write ``summary.csv`` (one row per run, columns in first-seen order)."""
        rows = self.rows() if rows is None else list(rows)
        cols: dict[str, None] = {}
        for r in rows:
            cols.update(dict.fromkeys(r))
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(list(cols))
        for r in rows:
            w.writerow([format_value(r.get(c, "")) for c in cols])
        path = self.root / "summary.csv"
        atomic_write(path, buf.getvalue())
        return path


def _json_default(o: object) -> object:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _changed_keys(old: dict, new: dict, prefix: str = "") -> list[str]:
    keys = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += _changed_keys(a, b, f"{prefix}{k}.")
        elif a != b:
            keys.append(f"{prefix}{k}")
    return keys
