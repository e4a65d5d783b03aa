"""Atomic file output: write under a temporary name in the same folder, rename when complete.

Every file rps3_mj writes (results ``.npz``/``.csv``, plots ``.png``, videos ``.mp4``, JSON
reports) goes through :func:`atomic_path`: the content is written to a hidden temporary file
next to the final one (same folder, so the rename is atomic on POSIX file systems, and the same
suffix, so tools that infer the format from the name, e.g. ffmpeg or matplotlib, still do), and
only a complete file is renamed into place. If writing fails or is interrupted (any exception,
including ``KeyboardInterrupt``), the temporary file is removed and nothing appears under the
final name; an existing file of that name is left untouched.

:class:`Outputs` is the ledger of one command: it refuses to replace a file that this run did not
create (unless ``overwrite``), and lists what was completed (for the "what was kept" message of
an interrupted command).

This module is part of the ground layer (no rps3_mj imports); it never prints.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import secrets
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "TEMP_MARK",
    "CsvTable",
    "Outputs",
    "atomic_path",
    "describe_files",
    "dumps_strict",
    "json_ready",
    "read_csv",
    "sidecar_path",
    "temporary_name",
]

#: Marker in the name of every temporary file (``.<name>.part-<random><suffix>``).
TEMP_MARK = ".part-"


def temporary_name(final: str | os.PathLike[str]) -> Path:
    """A fresh hidden temporary path next to ``final`` with the same suffix.

    ``rps3_out/run.npz`` -> ``rps3_out/.run.npz.part-1a2b3c4d.npz``.
    """
    p = Path(final)
    return p.with_name(f".{p.name}{TEMP_MARK}{secrets.token_hex(4)}{p.suffix}")


def _publish(tmp: Path, final: Path, overwrite: bool) -> None:
    """Rename ``tmp`` to ``final``; without ``overwrite`` never replace an existing file."""
    if overwrite:
        os.replace(tmp, final)
        return
    try:
        os.link(tmp, final)  # fails with FileExistsError if final exists (atomically)
    except FileExistsError:
        raise FileExistsError(f"{final} already exists; not replaced") from None
    except OSError:  # file system without hard links: check, then rename
        if final.exists():
            raise FileExistsError(f"{final} already exists; not replaced") from None
        os.replace(tmp, final)
        return
    tmp.unlink()


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike[str], *, overwrite: bool = True) -> Iterator[Path]:
    """Context manager yielding a temporary path to write; renamed to ``final`` on success.

    Args:
        final: the file to produce; its folder is created if missing.
        overwrite: replace an existing ``final``; ``False`` raises ``FileExistsError`` (checked
            before writing and again, atomically where the file system allows, at the rename).

    On any exception (also ``KeyboardInterrupt`` and ``SystemExit``) the temporary file is
    removed and ``final`` is left as it was.
    """
    path = Path(final)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a directory")
    if not overwrite and path.exists():
        raise FileExistsError(f"{path} already exists; not replaced")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to the temporary file {tmp}")
        _publish(tmp, path, overwrite)
    except OSError as exc:
        if exc.errno is None or str(path) in str(exc):
            raise
        # the writer's error names the hidden temporary file, or no file (ENOSPC from a
        # flush): name the file the user asked for
        raise type(exc)(exc.errno, f"{exc.strerror or exc} (writing {path})") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


class Outputs:
    """The files one command writes: no clobbering, and a record of what was completed.

    Args:
        overwrite: allow replacing files that existed before this run (``--overwrite``).

    Attributes:
        created: final paths completed by this run, in order.
    """

    def __init__(self, *, overwrite: bool = False) -> None:
        self.overwrite = bool(overwrite)
        self.created: list[Path] = []
        self._before: dict[Path, tuple[int, int, int] | None] = {}

    def may_write(self, path: str | os.PathLike[str]) -> bool:
        """Whether ``path`` may be (re)written: new, created by this run, or ``overwrite``."""
        p = Path(path)
        return self.overwrite or not p.exists() or p in self.created

    def check(self, paths: Iterable[str | os.PathLike[str]]) -> None:
        """Raise ``FileExistsError`` naming every path that exists and may not be replaced."""
        wanted = [Path(p) for p in paths]
        for p in wanted:
            if p not in self._before:
                self._before[p] = _identity(p)
        taken = [p for p in wanted if not self.may_write(p)]
        if taken:
            names = ", ".join(str(p) for p in taken[:4]) + (
                f" and {len(taken) - 4} more" if len(taken) > 4 else ""
            )
            raise FileExistsError(
                f"{names} already exist{'s' if len(taken) == 1 else ''} (not written by this "
                f"run); pass --overwrite to replace, or choose another output"
            )

    @contextlib.contextmanager
    def write(self, path: str | os.PathLike[str]) -> Iterator[Path]:
        """:func:`atomic_path` for ``path`` under this ledger's rule; records it when done."""
        p = Path(path)
        self.check([p])
        with atomic_path(p, overwrite=self.overwrite or p in self.created) as tmp:
            yield tmp
        if p not in self.created:
            self.created.append(p)

    def record(self, paths: Iterable[str | os.PathLike[str]]) -> None:
        """Record paths completed by a writer that did its own atomic write."""
        for path in paths:
            p = Path(path)
            if p not in self.created:
                self.created.append(p)

    def kept(self) -> list[Path]:
        """The complete files this run left on disk, read from the disk (not from what the
        writers reported, which an interrupt or an error can cut short): every path passed
        to :meth:`check` or recorded that exists now and is not the file that was there
        before the run (new, or replaced under ``overwrite``), in the order planned."""
        out = []
        for p in dict.fromkeys([*self._before, *self.created]):
            now = _identity(p)
            if now is not None and (p not in self._before or now != self._before[p]):
                out.append(p)
        return out


def _identity(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime in ns) of a file, None if there is none: a replaced file (a rename
    onto it) has a new inode."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def describe_files(paths: Sequence[Path], *, limit: int = 12) -> str:
    """``"3 complete file(s) in out: a.npz, a.csv, b.png"`` (names relative to their common
    folder; at most ``limit`` names, then ``"and N more"``); ``"no complete file"`` if none."""
    if not paths:
        return "no complete file"
    folders = {p.parent for p in paths}
    names = [p.name for p in paths] if len(folders) == 1 else [str(p) for p in paths]
    shown = ", ".join(names[:limit]) + (
        f" and {len(names) - limit} more" if len(names) > limit else ""
    )
    where = f" in {next(iter(folders))}" if len(folders) == 1 else ""
    return f"{len(paths)} complete file(s){where}: {shown}"


def json_ready(obj: Any) -> Any:
    """A copy of ``obj`` that strict JSON can hold: non-finite floats (NaN, +-Infinity) become
    ``None`` (JSON ``null``), numpy scalars and arrays become Python numbers and lists, tuples
    become lists. ``null`` in rps3 metadata therefore means "not a finite number" (e.g. no force
    limit, an SMC margin without a disturbance bound, a reaching time never reached)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return json_ready(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`json_ready` ``(obj)`` with ``allow_nan=False`` (strict JSON)."""
    return json.dumps(json_ready(obj), allow_nan=False, **kwargs)


def sidecar_path(table: str | os.PathLike[str]) -> Path:
    """The metadata sidecar of a CSV table: ``run.csv`` -> ``run.json`` (same folder)."""
    p = Path(table)
    return (
        p.with_name(p.stem + ".json")
        if p.suffix.lower() == ".csv"
        else p.with_name(p.name + ".json")
    )


@dataclass(frozen=True)
class CsvTable:
    """A CSV table as :func:`read_csv` reads it.

    Attributes:
        header: the column names (first line of the table).
        rows: the data rows, as strings (one list per line, as ``csv.reader`` gives them).
        metadata: the table's metadata: its sidecar ``<name>.json``, or the ``# {json}`` line
            that began rps3 CSVs before the sidecar existed; ``None`` when it has neither.
    """

    header: list[str]
    rows: list[list[str]]
    metadata: dict[str, Any] | None


def read_csv(path: str | os.PathLike[str]) -> CsvTable:
    """Read a CSV table rps3_mj wrote, in either layout.

    The current layout begins with the header (any CSV reader takes it as it is) and keeps its
    metadata in the sidecar :func:`sidecar_path`; the old layout (``rps3 simulate`` before the
    sidecar) began with one ``# {json}`` line, then the header. Both are read; a sidecar wins
    over a comment line if a file has both.

    Raises:
        FileNotFoundError: no such file. ValueError: no header, or metadata that is not a
            JSON object; the message names the file.
    """
    p = Path(path)
    with open(p, encoding="utf-8", newline="") as fh:
        first = fh.readline()
        meta: Any = None
        if first.startswith("#"):
            try:
                meta = json.loads(first[1:])
            except ValueError as exc:
                raise ValueError(f"{p}: the leading '#' line is not JSON ({exc})") from None
        else:
            fh.seek(0)
        lines = list(csv.reader(fh))
    if not lines:
        raise ValueError(f"{p}: no header line (empty table)")
    side = sidecar_path(p)
    if side.exists():
        try:
            meta = json.loads(side.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ValueError(f"{side}: the metadata sidecar is not JSON ({exc})") from None
    if meta is not None and not isinstance(meta, dict):
        raise ValueError(f"{p}: metadata is not a JSON object")
    return CsvTable(header=lines[0], rows=[r for r in lines[1:] if r], metadata=meta)
