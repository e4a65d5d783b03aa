"""The paper's claims (c)-(f) as probabilities over the built-in robustness studies
(:mod:`rps3_mj.studies.robustness.builtin`), and the combined report that states them.

Each claim function takes a study's :class:`rps3_mj.studies.robustness.spec.StudySpec` and its
summary rows (``summary.csv``, :func:`rps3_mj.studies.robustness.summary.read_summary`: one
dict per run, with ``point``, ``sample``, ``controller``, ``status``, ``success`` and the
metrics) and returns report lines and ``{level: (k, n, deterministic)}``: ``k`` of ``n``
paired draws (same sample, both controllers) for which the claim holds, ``deterministic`` when
every run of the level is identical (nothing drawn enters it). Errors are in rad (phi, theta)
and m (Zc), forces in N. :func:`rebuild_study_reports` remakes every study's ``report.md`` from
its stored summary (no simulation). Used by ``validate/robustness.py``; nothing is printed.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.studies.robustness.builtin import STUDIES
from rps3_mj.studies.robustness.spec import StudySpec, parse_spec, steady_column
from rps3_mj.studies.robustness.store import atomic_write
from rps3_mj.studies.robustness.summary import read_summary, report_markdown
from rps3_mj.studies.statistics import (
    identical_rows,
    margins,
    median,
    paired_test,
    proportion,
    ratio_interval,
)

__all__ = [
    "StudyResult",
    "claim_c",
    "claim_d_e",
    "claim_f",
    "claims_report",
    "level_label",
    "plants_agree",
    "rebuild_study_reports",
    "success_lines",
    "where",
    "worst_case_lines",
]


class StudyResult(NamedTuple):
    """One study: its spec, its summary rows (one dict per run) and its wall time (s)."""

    spec: StudySpec
    rows: list[dict]
    wall_s: float


def _p(k: int, n: int, det: bool = False) -> str:
    """``k/n = p (95% CI lo-hi)``, or ``holds (deterministic, n identical runs)``."""
    return proportion(k, n, deterministic=det).text()


def _det(rows: Sequence[dict], point: int) -> bool:
    """Every run of the grid point is identical per controller (nothing drawn enters it)."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        if r["point"] == point:
            by.setdefault(r["controller"], []).append(r)
    return bool(by) and all(identical_rows(v) for v in by.values())


def _pairs(rows: Sequence[dict], point: int) -> list[tuple[dict, dict]]:
    by: dict[int, dict] = {}
    for r in rows:
        if r["point"] == point:
            by.setdefault(r["sample"], {})[r["controller"]] = r
    return [(v["smc"], v["fl"]) for _, v in sorted(by.items()) if len(v) == 2]


def _ok_pairs(rows: Sequence[dict], point: int) -> list[tuple[dict, dict]]:
    """The (SMC, FL) pairs of the grid point where both runs are ``ok``."""
    return [(s, f) for s, f in _pairs(rows, point) if _ok(s) and _ok(f)]


def _feasible(rows: Sequence[dict], point: int, controller: str) -> list[dict]:
    """The feasible runs of one controller at the grid point."""
    return [
        r
        for r in rows
        if r["point"] == point and r["controller"] == controller and r["status"] != "infeasible"
    ]


def _successes(runs: Iterable[dict]) -> int:
    return sum(bool(r["success"]) for r in runs)


def _ok(r: dict) -> bool:
    return r["status"] == "ok"


def _block(paragraphs: Sequence[str], items: Sequence[str]) -> list[str]:
    """Report lines: each paragraph (or heading) and a blank line, one bullet per item, a
    blank line."""
    return [x for p in paragraphs for x in (p, "")] + [f"- {x}" for x in items] + [""]


def _rms(r: dict, k: int) -> float:
    return float(r[steady_column("rms", k)])


def level_label(g: dict) -> str:
    """A grid point's values as a label: ``{"mismatch.scale": 1.0}`` -> ``"scale 1"``."""
    return ", ".join(
        f"{k.split('.')[-1]} {v:g}" if isinstance(v, float) else f"{k.split('.')[-1]} {v}"
        for k, v in g.items()
    )


def claim_c(spec: StudySpec, rows: Sequence[dict]) -> tuple[list[str], dict]:
    """(c) per level: SMC's peak force below FL's (the fraction of draws; the peak is at
    t = 0, set by the fixed initial offset and the gains), with paired Wilcoxon tests of the
    peak and of the RMS force (the whole run), which says whether SMC also uses less force
    overall."""
    out, probs = [], {}
    for pt in spec.points:
        pairs = _ok_pairs(rows, pt.index)
        det = _det(rows, pt.index)
        k = sum(s["peak_force_N"] < f["peak_force_N"] for s, f in pairs)
        probs[level_label(pt.grid_values)] = (k, len(pairs), det)
        rms = paired_test(
            [s["rms_force_N"] for s, _ in pairs],
            [f["rms_force_N"] for _, f in pairs],
            deterministic=det,
        )
        out.append(
            f"{level_label(pt.grid_values)}: peak {_p(k, len(pairs), det)}; RMS force "
            f"median SMC {median(s['rms_force_N'] for s, _ in pairs):.1f} N vs FL "
            f"{median(f['rms_force_N'] for _, f in pairs):.1f} N, {rms.text('SMC', 'FL')}"
        )
    return out, probs


def claim_f(
    spec: StudySpec, rows: Sequence[dict], fl_probs: dict | None = None
) -> tuple[list[str], dict]:
    """(f): FL's steady RMS error >= 10x its exact-model value on some axis AND SMC inside
    the band. ``fl_probs`` (if given) receives per level the fraction of draws where FL
    leaves the band: the informative half (10x an exact-model error of ~6 urad is still
    small). The exact-model value of a draw is FL's run of the same sample at the grid point
    with ``mismatch.scale = 0`` and the same other grid values (the same sensor noise: the
    noise depends on the sample only)."""
    scale_key = "mismatch.scale"
    if not any(pt.grid_values.get(scale_key) == 0.0 for pt in spec.points):
        return ["(needs the scale-0 level)"], {}

    def others(pt):
        return tuple((k, v) for k, v in pt.grid_values.items() if k != scale_key)

    zero = {others(pt): pt.index for pt in spec.points if pt.grid_values[scale_key] == 0.0}
    fl_rms = {
        (r["point"], r["sample"]): [_rms(r, k) for k in range(3)]
        for r in rows
        if r["controller"] == "fl" and _ok(r)
    }
    out, probs = [], {}
    for pt in spec.points:
        if pt.grid_values[scale_key] == 0.0 or others(pt) not in zero:
            continue
        z = zero[others(pt)]
        pairs = [
            (s, f)
            for s, f in _pairs(rows, pt.index)
            if s["status"] != "infeasible" and f["status"] != "infeasible"
        ]
        n = len(pairs)
        degr = []
        for _, f in pairs:
            ref = fl_rms.get((z, f["sample"]))
            degr.append(
                bool(
                    _ok(f)
                    and ref is not None
                    and max(_rms(f, k) / ref[k] if ref[k] > 0 else math.inf for k in range(3))
                    >= 10.0
                )
            )
        smc_in = [bool(s["success"]) for s, _ in pairs]
        both = sum(d and s for d, s in zip(degr, smc_in, strict=True))
        level = level_label(pt.grid_values)
        # identical runs here AND at the exact-model level they are compared with
        det = _det(rows, pt.index) and _det(rows, z)
        fl_in = _successes(f for _, f in pairs)
        probs[level] = (both, n, det)
        if fl_probs is not None:
            fl_probs[level] = (n - fl_in, n, det)
        out.append(
            f"{level}: (f) holds in {_p(both, n, det)}; SMC inside the band "
            f"{_p(sum(smc_in), n, det)}; FL degraded >= 10x {_p(sum(degr), n, det)}; "
            f"FL inside the band {_p(fl_in, n, det)}"
        )
    return out, probs


def claim_d_e(spec: StudySpec, rows: Sequence[dict]) -> tuple[list[str], list[str], dict, dict]:
    """(d) per step level: FL's absolute mean steady Zc error beyond the band's Zc half-width while
    SMC's is inside; (e) per sine level: SMC's steady RMS error below FL's on every axis (with
    paired tests and FL/SMC ratios). Returns the (d) lines, the (e) lines, and their
    ``{level: (k, n, deterministic)}``."""
    d_lines, e_lines, d_probs, e_probs = [], [], {}, {}
    band_z = spec.points[0].band[2]
    for pt in spec.points:
        kind = pt.grid_values.get("disturbance.kind")
        amp = pt.grid_values.get("disturbance.amplitude")
        pairs = _ok_pairs(rows, pt.index)
        n = len(pairs)
        if kind == "step":
            k = sum(
                abs(f["mean_steady_Zc_m"]) > band_z >= abs(s["mean_steady_Zc_m"]) for s, f in pairs
            )
            det = _det(rows, pt.index)
            fl_off = [abs(f["mean_steady_Zc_m"]) for _, f in pairs]
            smc_off = [abs(s["mean_steady_Zc_m"]) for s, _ in pairs]
            eps_fm = [float(s["smc_eps_margin"]) for s, _ in pairs]
            band_margin = margins(band_z, smc_off)
            d_probs[f"step {amp:g} N"] = (k, n, det)
            d_lines.append(
                f"step {amp:g} N: {_p(k, n, det)}; median |Zc offset| FL "
                f"{median(fl_off) * 1e3:.3g} mm, SMC {median(smc_off) * 1e3:.3g} mm; "
                f"SMC's Zc margin (band - |offset|) {band_margin.text(1e3, 'mm')}; "
                f"SMC success {_p(_successes(s for s, _ in pairs), n, det)}; "
                f"median SMC eps / f_m {median(eps_fm) if amp else math.inf:.3g}"
            )
        elif kind == "sine":
            det = _det(rows, pt.index)
            k = sum(all(_rms(s, j) < _rms(f, j) for j in range(3)) for s, f in pairs)
            e_probs[f"sine {amp:g} N"] = (k, n, det)
            tests = "; ".join(
                f"{X_NAMES[j]} "
                + paired_test(
                    [_rms(s, j) for s, _ in pairs],
                    [_rms(f, j) for _, f in pairs],
                    deterministic=det,
                ).text("SMC", "FL")
                for j in range(3)
            )
            ratios = ", ".join(
                f"{X_NAMES[j]} "
                + ratio_interval(
                    [_rms(f, j) for _, f in pairs], [_rms(s, j) for s, _ in pairs]
                ).text()
                for j in range(3)
            )
            e_lines.append(
                f"sine {amp:g} N: {_p(k, n, det)}; SMC success "
                f"{_p(_successes(s for s, _ in pairs), n, det)}, FL success "
                f"{_p(_successes(f for _, f in pairs), n, det)}; steady RMS, "
                f"paired: {tests}; FL/SMC ratio of median steady RMS (paired bootstrap "
                f"95% CI): {ratios}"
            )
    return d_lines, e_lines, d_probs, e_probs


def where(probs: dict) -> str:
    """Levels where a claim holds (P >= 0.95), is uncertain, or breaks (P < 0.5), each with
    its fraction and 95% Wilson interval (a deterministic level: its verdict, no interval).
    ``probs``: ``{level: (k, n, deterministic)}``."""
    groups: dict[str, list[str]] = {
        "holds (P >= 0.95)": [],
        "uncertain (0.5 <= P < 0.95)": [],
        "breaks (P < 0.5)": [],
    }
    for level, (k, n, det) in probs.items():
        if n == 0:
            continue
        p = k / n
        key = (
            "holds (P >= 0.95)"
            if p >= 0.95
            else "breaks (P < 0.5)"
            if p < 0.5
            else "uncertain (0.5 <= P < 0.95)"
        )
        groups[key].append(f"{level} {proportion(k, n, deterministic=det).short()}")
    return "; ".join(f"{k}: {', '.join(v)}" for k, v in groups.items() if v) or "no runs"


def plants_agree(
    an_spec: StudySpec, an_rows: Sequence[dict], mj_spec: StudySpec, mj_rows: Sequence[dict]
) -> list[str]:
    """Paired by draw: the MuJoCo study uses the same seed, so sample i is the same draw.
    The absolute relative difference per quantity (the peak force apart: it sits at t = 0, set by
    the initial offset and the gains, identical on both plants by construction)."""
    out = []
    an_scale = {pt.grid_values["mismatch.scale"]: pt.index for pt in an_spec.points}
    names = [f"steady RMS {a}" for a in X_NAMES] + ["RMS force", "peak force (t = 0)"]
    for pt in mj_spec.points:
        scale = pt.grid_values["mismatch.scale"]
        if scale not in an_scale:
            continue
        a = {(r["sample"], r["controller"]): r for r in an_rows if r["point"] == an_scale[scale]}
        rel: list[list[float]] = [[] for _ in names]
        succ_same, n = 0, 0
        for r in mj_rows:
            if r["point"] != pt.index or (r["sample"], r["controller"]) not in a:
                continue
            q = a[(r["sample"], r["controller"])]
            if not (_ok(r) and _ok(q)):
                continue
            n += 1
            succ_same += bool(r["success"]) == bool(q["success"])
            for k in range(3):
                if _rms(q, k) > 0:
                    rel[k].append(abs(_rms(r, k) / _rms(q, k) - 1.0))
            rel[3].append(abs(r["rms_force_N"] / q["rms_force_N"] - 1.0))
            rel[4].append(abs(r["peak_force_N"] / q["peak_force_N"] - 1.0))
        if n:
            per = "; ".join(
                f"{name} median {median(v):.2g}, max {max(v):.2g}"
                for name, v in zip(names, rel, strict=True)
                if v
            )
            out.append(
                f"scale {scale:g}: {n} paired runs; success verdict identical in "
                f"{succ_same}/{n}; |relative difference| MuJoCo vs analytic: {per}"
            )
    return out


def success_lines(spec: StudySpec, rows: Sequence[dict]) -> list[str]:
    """Per grid point: each controller's success rate (the feasible runs; 95% Wilson
    interval or deterministic) and how many runs diverged."""
    out = []
    for pt in spec.points:
        parts = []
        for c in spec.controllers:
            rs = _feasible(rows, pt.index, c)
            parts.append(f"{c.upper()} {_p(_successes(rs), len(rs), identical_rows(rs))}")
            div = sum(r["status"] == "diverged" for r in rs)
            if div:
                parts[-1] += f", {div} diverged"
        out.append(f"{level_label(pt.grid_values)}: " + "; ".join(parts))
    return out


def worst_case_lines(found: Sequence[dict]) -> list[str]:
    """One line per record of the worst-case search (``worst_case.json``): the worst draw,
    where it is in the box, the worst corner, and whether Monte Carlo saw as bad a draw."""
    out = []
    for w in found:
        where = ", ".join(f"{k} {100 * v:+.1f}%" for k, v in w["mismatch"].items())
        corner = all(abs(abs(z) - 1.0) < 1e-9 for z in w["z"])
        inside = "inside" if w["badness"] <= 1.0 else "outside"
        seen = f"Monte Carlo's worst of {w['mc_n']} draws {w['mc_badness']:.3g}: " + (
            "as bad or worse" if w["mc_as_bad"] else "not as bad"
        )
        out.append(
            f"{w['level']}, {w['controller'].upper()}: worst {w['badness']:.3g} x band "
            f"({inside} the band) at {where}{' (a corner)' if corner else ''}; worst corner "
            f"{w['corner_badness']:.3g}; {w['runs']} runs; {seen}."
        )
    return out


def _uncertainty_sections(results: Mapping[str, StudyResult], verdicts: list[str]) -> list[str]:
    """Claims (f) and (c) of the uncertainty study (verdicts appended)."""
    if "uncertainty" not in results:
        return []
    spec, rows, _ = results["uncertainty"]
    fl_out: dict = {}
    f_lines, f_probs = claim_f(spec, rows, fl_out)
    c_lines, c_probs = claim_c(spec, rows)
    verdicts += [
        f"- **(f)** model error (pose sensing): {where(f_probs)}.",
        f"- **FL leaves the band** (the informative half of (f)), model error: {where(fl_out)}.",
        f"- **(c)** peak force, model error: {where(c_probs)}.",
    ]
    f_intro = (
        "The controller's model is off by independent uniform errors within "
        "`scale x` Table 1's deviations (R 12.5 %, r 16.7 %, m_p 10 %, the three "
        "inertias together 10 %); the plant is nominal; pose sensing. (f) holds "
        "for a draw when FL's steady RMS error is at least 10x its exact-model "
        "value on some axis and SMC stays inside the band."
    )
    c_intro = (
        "Same draws, both controllers; fraction of draws where SMC's peak |F_i| is "
        "below FL's, per uncertainty level. The peak is the force at t = 0, set by the "
        "fixed initial offset and the gains (FL commands Kp |e(0)|, the SMC "
        "beta |e(0)| + eps): an algebraic fact rather than a finding; the RMS force over "
        "the run, with its paired test, says whether SMC uses less force overall:"
    )
    f_title = "## (f) Parameter uncertainty: FL degrades, SMC stays accurate"
    c_title = "## (c) SMC needs less peak force than FL"
    return _block([f_title, f_intro], f_lines) + _block([c_title, c_intro], c_lines)


def _worst_case_section(
    results: Mapping[str, StudyResult], worst_case: Sequence[dict] | None
) -> list[str]:
    """The worst-case search over the uncertainty box."""
    if "uncertainty" not in results or worst_case is None:
        return []
    gens = ", ".join(sorted({str(w.get("iterations", "?")) for w in worst_case}))
    intro = (
        "Random draws almost never visit the box's corners. Per level and controller: "
        "every corner of the box (R, r, m_p, I: 16), then scipy's differential evolution "
        f"over the box (population: the corners and the centre, {gens} generations; "
        "`--worst-case`). Badness = max over the axes of peak steady error / band (> 1: "
        "outside the band); the worst draw found, and whether any Monte-Carlo draw of the "
        "level was as bad (`worst_case.json`):"
    )
    title = "## Worst case over the uncertainty box"
    return _block([title, intro], worst_case_lines(worst_case))


def _plants_section(results: Mapping[str, StudyResult]) -> list[str]:
    """The analytic and MuJoCo uncertainty studies compared."""
    if "uncertainty_mujoco" not in results or "uncertainty" not in results:
        return []
    a, m = results["uncertainty"], results["uncertainty_mujoco"]
    intro = (
        f"The MuJoCo study runs the first {m[0].samples} draws of the analytic "
        "study (same seed, same sample index = same draw) on the MuJoCo plant:"
    )
    title = "## The two plants agree statistically"
    agree = _block([title, intro], plants_agree(a[0], a[1], m[0], m[1]))
    return agree + _block(["Success rates on MuJoCo:"], success_lines(*m[:2]))


def _disturbance_sections(results: Mapping[str, StudyResult], verdicts: list[str]) -> list[str]:
    """Claims (d), (e) and (c) under disturbances (verdicts appended)."""
    if "disturbance" not in results:
        return []
    spec, rows, _ = results["disturbance"]
    d_lines, e_lines, d_probs, e_probs = claim_d_e(spec, rows)
    c_lines, c_probs = claim_c(spec, rows)
    verdicts += [
        f"- **(d)** step disturbance, model error at scale 1: {where(d_probs)}.",
        f"- **(e)** sine disturbance, model error at scale 1: {where(e_probs)}.",
        f"- **(c)** peak force, disturbances: {where(c_probs)}.",
    ]
    d_head = [
        "## (d) Step disturbance: FL keeps a Zc offset beyond the band, SMC does not",
        (
            "With the uncertainty box at scale 1 (the paper's magnitude of model "
            "error, random direction); (d) holds for a draw when FL's |mean steady Zc "
            "error| exceeds 1 mm and SMC's does not."
        ),
    ]
    e_head = [
        "## (e) 1 Hz sine disturbance: SMC tracks every axis better than FL",
        "(e) holds for a draw when SMC's steady RMS error is below FL's on every axis.",
    ]
    c_head = ["(c) under disturbances (SMC's peak force, at t = 0, below FL's; RMS force):"]
    return _block(d_head, d_lines) + _block(e_head, e_lines) + _block(c_head, c_lines)


def _sensing_sections(results: Mapping[str, StudyResult], verdicts: list[str]) -> list[str]:
    """The sensing studies: success, (f), accuracy vs FL (verdicts appended)."""
    lines: list[str] = []
    for name, what in (("sensing_pose", "pose sensor"), ("sensing_encoders", "leg encoders")):
        if name not in results:
            continue
        spec, rows, _ = results[name]
        f_lines, f_probs = claim_f(spec, rows)
        acc, smc = {}, {}
        for pt in spec.points:
            level, det = level_label(pt.grid_values), _det(rows, pt.index)
            pairs = _ok_pairs(rows, pt.index)
            better = sum(all(_rms(s, j) < _rms(f, j) for j in range(3)) for s, f in pairs)
            acc[level] = (better, len(pairs), det)
            runs = _feasible(rows, pt.index, "smc")
            smc[level] = (_successes(runs), len(runs), det)
        f_head = f"(f) with the {what} (FL's exact-model value: the same draw's noise at scale 0):"
        lines += _block(
            [
                f"## Sensing: white noise on the {what}",
                "Success rate per (model error scale, noise std):",
            ],
            success_lines(spec, rows),
        )
        lines += _block([f_head], f_lines)
        lines += _block(
            ["SMC's steady RMS error below FL's on every axis:"],
            [f"{lv}: {_p(k, n, d)}" for lv, (k, n, d) in acc.items()],
        )
        verdicts += [
            f"- **(f)** model error, {what}: {where(f_probs)}.",
            f"- **SMC inside the band**, {what}: {where(smc)}.",
            f"- **SMC more accurate than FL on every axis**, {what}: {where(acc)}.",
        ]
    return lines


def claims_report(
    results: Mapping[str, StudyResult],
    *,
    command: str,
    notes: Sequence[str] = (),
    worst_case: Sequence[dict] | None = None,
) -> str:
    """The combined ``report.md`` (markdown) of the built-in studies in ``results`` (by study
    name, :data:`rps3_mj.studies.robustness.builtin.STUDIES`): where each of the paper's claims
    (c)-(f) holds, with what probability, and where it breaks; then a section per claim.

    Args:
        results: each study's spec, summary rows and wall time (s).
        command: the command line that made the studies, quoted in the first paragraph.
        notes: paragraphs for the top of the report.
        worst_case: the worst-case search's records (``worst_case.json``), if any.
    """
    lines = [
        "# Robustness of the paper's claims: Monte-Carlo studies",
        "",
        (
            f"Generated by `{command}` (`rps3 sweep` folders, one per study, each with its "
            "`spec.toml`, `summary.csv` (one row per run), `figures/` and `report.md`). "
            "Probabilities are fractions of random draws with 95% Wilson intervals; a level "
            "whose runs are all identical (nothing drawn enters it: model-error scale 0 without "
            "noise) is one experiment repeated and is reported as deterministic, without an "
            "interval. Medians are numpy.quantile's (the mean of the two middle values for an "
            "even count); 'SMC below FL' comes with a paired Wilcoxon signed-rank test over the "
            "same draws (two-sided p, rank-biserial effect size r in [-1, 1]). Every "
            "error is the TRUE error (true state minus reference) over the second half of "
            "the run; success = inside the band (2 mrad, 2 mrad, 1 mm) on every axis over "
            "that window."
        ),
        "",
    ]
    for note in notes:
        lines += [f"**Note.** {note}", ""]
    for name, (spec, _rows, wall) in results.items():
        p0 = spec.points[0]
        lines.append(
            f"- `{name}/`: {spec.n_runs} runs ({len(spec.points)} grid points x "
            f"{spec.samples} draws x 2 controllers), {p0.plant_name} plant, "
            f"{p0.duration:g} s per run, {wall:.0f} s wall on this machine."
        )
    lines.append("")
    head = len(lines)
    verdicts: list[str] = []
    lines += _uncertainty_sections(results, verdicts)
    lines += _worst_case_section(results, worst_case)
    lines += _plants_section(results)
    lines += _disturbance_sections(results, verdicts)
    lines += _sensing_sections(results, verdicts)
    lines[head:head] = (
        [
            "## Where each claim holds and where it breaks",
            "",
            (
                "Per level, the probability that the claim holds for a random draw: "
                "the fraction of draws, then its 95% Wilson interval in brackets "
                "(deterministic levels: the verdict of the one experiment) "
                "(the sections below give the counts and what was measured). A level "
                "is listed as holding when P >= 0.95, breaking when P < 0.5:"
            ),
            "",
        ]
        + verdicts
        + [""]
    )
    return "\n".join(lines)


def rebuild_study_reports(out: Path, names: Sequence[str] = STUDIES) -> dict[str, StudyResult]:
    """Rewrite the ``report.md`` of each study ``out/<name>`` (of ``names``) that has a
    ``summary.csv``, from that table, its ``spec.toml`` and ``timing.json`` (nothing is
    simulated; the figures the old report showed are kept), and return the studies found."""
    results: dict[str, StudyResult] = {}
    for name in names:
        folder = Path(out) / name
        if not (folder / "summary.csv").exists():
            continue
        text = (folder / "spec.toml").read_text(encoding="utf-8")
        spec = parse_spec(tomllib.loads(text), text=text)
        rows = read_summary(folder / "summary.csv")
        timing = folder / "timing.json"
        wall = float(json.loads(timing.read_text())["wall_s"]) if timing.exists() else math.nan
        old = (
            (folder / "report.md").read_text(encoding="utf-8")
            if (folder / "report.md").exists()
            else ""
        )
        figures = re.findall(r"^!\[[^]]*\]\((figures/[^)]+)\)$", old, flags=re.M)
        atomic_write(
            folder / "report.md", report_markdown(spec, rows, figures=figures, elapsed_s=wall)
        )
        results[name] = StudyResult(spec, rows, wall)
    return results
