"""Atomic output (rps3_mj.files) and the result files: temp-then-rename, no clobbering, strict
JSON, units in every CSV header, clear errors for files that are not results."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from rps3_mj.files import (
    TEMP_MARK,
    CsvTable,
    Outputs,
    atomic_path,
    dumps_strict,
    json_ready,
    read_csv,
)
from rps3_mj.sim.results import ARRAY_FIELDS, CSV_COLUMNS, Result


def _result(n: int = 5) -> Result:
    rng = np.random.default_rng(3)
    arrays = {k: rng.normal(size=(n,) if w == 1 else (n, w)) for k, w in ARRAY_FIELDS.items()}
    arrays["t"] = np.arange(n) * 1e-3
    arrays["s"][:] = np.nan  # FL: no sliding variable
    return Result(
        metadata={
            "controller": "fl",
            "margin": [math.inf, 1.5, -math.inf],
            "limit": math.nan,
            "nested": {"a": (1, np.float64(2.0))},
        },
        **arrays,
    )


def test_atomic_path_publishes_only_complete_files(tmp_path) -> None:
    final = tmp_path / "sub" / "a.txt"
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp.suffix == ".txt" and TEMP_MARK in tmp.name
        tmp.write_text("one")
        assert not final.exists()  # not under the final name while being written
    assert final.read_text() == "one"
    for exc in (RuntimeError("disk full"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with atomic_path(final) as tmp:
                tmp.write_text("half")
                raise exc
        assert final.read_text() == "one"  # the old file is untouched
    assert sorted(p.name for p in final.parent.iterdir()) == ["a.txt"]  # no temp left


def test_atomic_path_without_overwrite_refuses(tmp_path) -> None:
    final = tmp_path / "a.txt"
    final.write_text("theirs")
    with pytest.raises(FileExistsError, match=r"a\.txt already exists"):
        with atomic_path(final, overwrite=False) as tmp:
            tmp.write_text("mine")
    # someone else creates the file while we write: still not replaced
    other = tmp_path / "b.txt"
    with pytest.raises(FileExistsError):
        with atomic_path(other, overwrite=False) as tmp:
            tmp.write_text("mine")
            other.write_text("theirs")
    assert final.read_text() == other.read_text() == "theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_outputs_ledger_allows_rewriting_only_its_own_files(tmp_path) -> None:
    old = tmp_path / "old.png"
    old.write_text("x")
    led = Outputs()
    with pytest.raises(FileExistsError, match="--overwrite"):
        led.check([tmp_path / "new.png", old])
    with led.write(tmp_path / "new.png") as tmp:
        tmp.write_text("1")
    with led.write(tmp_path / "new.png") as tmp:  # created by this run: may be rewritten
        tmp.write_text("2")
    assert led.created == [tmp_path / "new.png"]
    assert (tmp_path / "new.png").read_text() == "2"
    with Outputs(overwrite=True).write(old) as tmp:
        tmp.write_text("y")
    assert old.read_text() == "y"


def test_json_is_strict_and_null_means_not_finite() -> None:
    text = dumps_strict({"a": [math.inf, np.nan, 1.0], "b": np.array([1.5, -np.inf])})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON {c}")) == {
        "a": [None, None, 1.0],
        "b": [1.5, None],
    }
    assert json_ready((np.int64(3), np.float32(0.5))) == [3, 0.5]


def test_result_files_are_strict_json_with_units_in_every_column(tmp_path) -> None:
    r = _result()
    npz, csv_path, side = r.save(tmp_path / "run.v2")  # a dot in the stem is kept
    assert (npz.name, csv_path.name, side.name) == ("run.v2.npz", "run.v2.csv", "run.v2.json")
    lines = csv_path.read_text().splitlines()
    header = lines[0].split(",")  # the header is the first line (no metadata comment)
    meta = json.loads(side.read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert meta["margin"] == [None, 1.5, None] and meta["limit"] is None
    assert tuple(header) == CSV_COLUMNS and len(header) == sum(ARRAY_FIELDS.values())
    units = ("_s", "_rad", "_m", "_N", "_rad_per_s", "_m_per_s", "_rad_per_s2", "_m_per_s2")
    assert all(h.endswith(units) for h in header), [h for h in header if not h.endswith(units)]
    assert len(set(header)) == len(header)
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, header.index("F2_N")], r.F[:, 1], rtol=1e-9)
    np.testing.assert_allclose(data[:, header.index("Zc_m")], r.x[:, 2], rtol=1e-9)
    back = Result.load(npz)
    assert back.metadata == json_ready(r.metadata) == meta
    np.testing.assert_array_equal(back.e, r.e)
    with pytest.raises(FileExistsError):
        r.save(tmp_path / "run.v2", overwrite=False)
    # the sidecar alone counts as "taken": nothing is written over it
    npz.unlink(), csv_path.unlink()
    side.write_text("someone else's\n")
    with pytest.raises(FileExistsError, match=r"run\.v2\.json"):
        r.save(tmp_path / "run.v2", overwrite=False)
    assert side.read_text() == "someone else's\n" and not npz.exists() and not csv_path.exists()


def test_result_csv_reads_with_csv_module_and_pandas(tmp_path) -> None:
    """Other tools read the table with no options: csv.reader, and pandas where installed."""
    import csv

    r = _result()
    _, csv_path, _ = r.save(tmp_path / "run")
    with open(csv_path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == 1 + len(r)
    assert float(rows[3][CSV_COLUMNS.index("F1_N")]) == pytest.approx(r.F[2, 0], rel=1e-9)
    try:
        import pandas as pd
    except ImportError:
        pass  # the csv module above is the option-free reader then
    else:
        df = pd.read_csv(csv_path)
        assert tuple(df.columns) == CSV_COLUMNS and len(df) == len(r)
        np.testing.assert_allclose(df["Zc_m"].to_numpy(), r.x[:, 2], rtol=1e-9)


def test_result_csv_is_read_back_in_both_layouts(tmp_path) -> None:
    """The current layout (header first, sidecar) and the old one (a leading '# {json}' line,
    no sidecar, as rps3 simulate wrote before) give the same table and metadata."""
    r = _result()
    _, csv_path, side = r.save(tmp_path / "new")
    old = tmp_path / "old.csv"
    old.write_text("# " + side.read_text().replace("\n", "") + "\n" + csv_path.read_text())
    new_t, old_t = read_csv(csv_path), read_csv(old)
    assert new_t.header == old_t.header == list(CSV_COLUMNS)
    assert new_t.rows == old_t.rows and len(new_t.rows) == len(r)
    assert new_t.metadata == old_t.metadata == json_ready(r.metadata)
    for path in (csv_path, old):
        back = Result.from_csv(path)
        np.testing.assert_allclose(back.F, r.F, rtol=1e-9)
        np.testing.assert_allclose(back.x, r.x, rtol=1e-9, atol=1e-300)
        assert back.metadata == json_ready(r.metadata)
    (tmp_path / "plain.csv").write_text("a,b\n1,2\n")
    assert read_csv(tmp_path / "plain.csv") == CsvTable(["a", "b"], [["1", "2"]], None)
    with pytest.raises(ValueError, match=r"plain\.csv.*missing column"):
        Result.from_csv(tmp_path / "plain.csv")
    (tmp_path / "bad.csv").write_text("# {not json\na\n")
    with pytest.raises(ValueError, match=r"bad\.csv.*not JSON"):
        read_csv(tmp_path / "bad.csv")


def test_load_names_the_file_and_the_problem(tmp_path) -> None:
    good, *_ = _result().save(tmp_path / "good")
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:300])
    np.savez(tmp_path / "foreign.npz", t=np.zeros(3))
    np.savez(
        tmp_path / "badmeta.npz",
        metadata=np.array("{not json"),
        **{k: getattr(_result(), k) for k in ARRAY_FIELDS},
    )
    np.savez(
        tmp_path / "shape.npz",
        metadata=np.array("{}"),
        **dict({k: getattr(_result(), k) for k in ARRAY_FIELDS}, F=np.zeros((5, 2))),
    )
    cases = {
        "empty.npz": "empty file",
        "cut.npz": "not an .npz/zip archive",
        "foreign.npz": "missing field(s) x, xd",
        "badmeta.npz": "metadata is not JSON",
        "shape.npz": "Result.F must have shape",
        "good.csv": "CSV export",
    }
    for name, why in cases.items():
        with pytest.raises(ValueError, match=re.escape(why)) as info:
            Result.load(tmp_path / name)
        assert name in str(info.value)
    with pytest.raises(IsADirectoryError):
        Result.load(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"nope\.npz"):
        Result.load(tmp_path / "nope.npz")
    assert len(Result.load(tmp_path / "good")) == 5  # the suffix may be omitted
