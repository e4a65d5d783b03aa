"""Atomic output (rps3_mj.files) and the result files: temp-then-rename, no clobbering, strict
JSON, units in every CSV header, clear errors for files that are not results."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from rps3_mj.files import TEMP_MARK, Outputs, atomic_path, dumps_strict, json_ready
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
    npz, csv = r.save(tmp_path / "run.v2")  # a dot in the stem is kept, not taken as suffix
    assert (npz.name, csv.name) == ("run.v2.npz", "run.v2.csv")
    lines = csv.read_text().splitlines()
    meta = json.loads(lines[0][2:], parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert meta["margin"] == [None, 1.5, None] and meta["limit"] is None
    header = lines[1].split(",")
    assert tuple(header) == CSV_COLUMNS and len(header) == sum(ARRAY_FIELDS.values())
    units = ("_s", "_rad", "_m", "_N", "_rad_per_s", "_m_per_s", "_rad_per_s2", "_m_per_s2")
    assert all(h.endswith(units) for h in header), [h for h in header if not h.endswith(units)]
    assert len(set(header)) == len(header)
    data = np.loadtxt(csv, delimiter=",", skiprows=2)
    np.testing.assert_allclose(data[:, header.index("F2_N")], r.F[:, 1], rtol=1e-9)
    np.testing.assert_allclose(data[:, header.index("Zc_m")], r.x[:, 2], rtol=1e-9)
    back = Result.load(npz)
    assert back.metadata == json_ready(r.metadata)
    np.testing.assert_array_equal(back.e, r.e)
    with pytest.raises(FileExistsError):
        r.save(tmp_path / "run.v2", overwrite=False)


def test_load_names_the_file_and_the_problem(tmp_path) -> None:
    good, _ = _result().save(tmp_path / "good")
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
