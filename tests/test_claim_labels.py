"""Claim rows say what they are: the paper's statement or an extension, and for a failure
whether it is about the method or the gains; the tables also as LaTeX (booktabs)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rps3_mj.outputs.latex import booktabs, claims_latex, escape
from rps3_mj.studies import paper as rp

COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "figures" / "claims.json"


def test_verdict_says_what_a_failure_is_about() -> None:
    gains = rp.ClaimCheck("d'", "mujoco", "s", False, failure="gains")
    method = rp.ClaimCheck("c.run", "mujoco", "s", False, source="extension", failure="method")
    assert gains.verdict == "not reproduced with these gains"
    assert method.verdict == "does not hold" and method.to_dict()["failure"] == "method"
    assert rp.ClaimCheck("a", "mujoco", "s", True).to_dict()["source"] == "paper"
    with pytest.raises(ValueError, match="source"):
        rp.ClaimCheck("a", "mujoco", "s", True, source="ours")
    with pytest.raises(ValueError, match="failure"):
        rp.ClaimCheck("a", "mujoco", "s", False, failure="luck")


def test_committed_claims_are_labelled() -> None:
    claims = {(c["plant"], c["claim"]): c for c in json.loads(COMMITTED.read_text())}
    for plant in ("mujoco", "analytic"):
        # the encoder rows are an extension (the paper's figs. 16-17 imply the true pose)
        for cid, c in claims.items():
            if cid[1].endswith(".encoders"):
                assert c["source"] == "extension", cid
        # (d'), (f'') and the introduction's FL statement: not reproduced with these gains
        for cid in ("d'", "f''", "intro"):
            assert claims[plant, cid]["verdict"] == "not reproduced with these gains"
        # (c) over the run: RMS force and the peak after the reaching phase, an extension
        run = claims[plant, "c.run"]
        assert run["source"] == "extension" and run["failure"] == "method"
        n = run["numbers"]
        assert n["smc_rms_force_N"] > n["fl_rms_force_N"]  # 168.4 vs 168.3 N
        assert n["smc_peak_force_after_reaching_N"] > n["fl_peak_force_after_reaching_N"]
        assert claims[plant, "c"]["verdict"] == "holds"  # the t = 0 peak
    assert claims["mujoco", "f.uncertain.encoders"]["failure"] == "method"


def test_booktabs_table_is_escaped_and_ruled() -> None:
    tex = booktabs(["a_b", "c"], [["50%", "x & y"]], caption="t", label="tab:t")
    assert r"\toprule" in tex and r"\midrule" in tex and r"\bottomrule" in tex
    assert r"a\_b & c \\" in tex and r"50\% & x \& y \\" in tex
    assert escape("f''_{m}") == r"f''\_\{m\}"
    with pytest.raises(ValueError, match="cells"):
        booktabs(["a"], [["1", "2"]])
    claims = [rp.ClaimCheck("d'", "mujoco", "s", False, failure="gains")]
    row = [ln for ln in claims_latex(claims).splitlines() if ln.startswith("d'")]
    assert row == [r"d' & paper & mujoco & not reproduced with these gains & the gains \\"]
