"""One self-contained validation page (``rps3 report``): every check with its numbers, its
tolerance, what it was compared against and the command that regenerates it.

The page gathers the committed (or freshly written) result folders:

==========================  ==================================================================
``model_vs_mujoco/``        ``results.json``: analytic model vs MuJoCo (kinematics, Jacobians,
                            dynamics, open loop); ``validate/model_vs_mujoco.py``
``figures/``                ``claims.json``, ``metrics.csv``, Figs. 4-18: the paper's section 4
                            (``validate/paper_figures.py``)
``robustness/``             one ``rps3 sweep`` folder per study (``spec.toml``, ``summary.csv``,
                            ``figures/``) and ``report.md`` (``validate/robustness.py``)
``leg_mass/``               ``leg_mass.json``, ``legs_vs_mujoco.csv`` (``validate/leg_mass_study.py``,
                            ``validate/legs_vs_mujoco.py``)
==========================  ==================================================================

plus the bare-scene table of the shipped ``models/README.md`` (``rps3_mj.models``, in the
wheel too) and the running environment. :func:`find_sources` finds those folders under the
directories given (each either such a folder or a parent of several, e.g. a checkout's
``docs/``); :func:`build_report` reads them into :class:`Check` rows and sections;
:func:`render_html` renders the Jinja2 template shipped in ``rps3_mj/outputs/templates/`` with
every image inlined as a ``data:`` URI and the styles inline: the page needs no network and no
other file. Nothing here prints; :func:`write_report` writes atomically.
"""

from __future__ import annotations

import base64
import json
import math
import os
import platform
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from rps3_mj.files import atomic_path, read_csv

__all__ = [
    "Check",
    "Figure",
    "Report",
    "Section",
    "Sources",
    "build_report",
    "checkout_docs",
    "environment",
    "find_sources",
    "render_html",
    "write_report",
]

#: The result kinds the page knows, in page order, with the file that marks each folder.
KINDS = ("model_vs_mujoco", "figures", "robustness", "leg_mass")


@dataclass(frozen=True)
class Sources:
    """The result folders found (``None``: not found) and where they were looked for."""

    model_vs_mujoco: Path | None = None
    figures: Path | None = None
    robustness: tuple[Path, ...] = ()
    robustness_report: Path | None = None
    leg_mass: Path | None = None
    searched: tuple[Path, ...] = ()

    def found(self) -> list[str]:
        """Names of the kinds found."""
        out = [k for k in ("model_vs_mujoco", "figures", "leg_mass") if getattr(self, k)]
        return out + (["robustness"] if self.robustness else [])


def checkout_docs() -> Path | None:
    """The repository's ``docs/`` folder when the package runs from a checkout (an editable
    install or ``PYTHONPATH``); ``None`` for an installed wheel, which does not ship them."""
    root = Path(__file__).resolve().parents[2]
    docs = root / "docs"
    return docs if (docs / "paper_reproduction.md").exists() else None


def _kind(d: Path) -> str | None:
    if (d / "results.json").exists() and (d / "open_loop.csv").exists():
        return "model_vs_mujoco"
    if (d / "claims.json").exists() and (d / "metrics.csv").exists():
        return "figures"
    if (d / "spec.json").exists() and (d / "summary.csv").exists():
        return "study"
    if (d / "leg_mass.json").exists():
        return "leg_mass"
    return None


def find_sources(dirs: Sequence[str | os.PathLike[str]]) -> Sources:
    """The result folders in ``dirs``: each dir is one result folder (recognised by its files)
    or a parent whose sub-folders (two levels deep) are; the first found of a kind wins, every
    study folder is kept (one robustness study per ``rps3 sweep`` folder).

    Raises:
        FileNotFoundError: a dir that does not exist; NotADirectoryError: a file.
    """
    found: dict[str, Path] = {}
    studies: list[Path] = []
    report_md: Path | None = None
    searched = []
    for d in dirs:
        p = Path(d)
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such folder")
        if not p.is_dir():
            raise NotADirectoryError(f"{p} is not a folder")
        searched.append(p)
        level1 = sorted(q for q in p.iterdir() if q.is_dir())
        level2 = [r for q in level1 for r in sorted(q.iterdir()) if r.is_dir()]
        for q in [p, *level1, *level2]:
            k = _kind(q)
            if k == "study":
                if q not in studies:
                    studies.append(q)
                if report_md is None and (q.parent / "report.md").exists() and q.parent != p.parent:
                    report_md = q.parent / "report.md"
            elif k is not None and k not in found:
                found[k] = q
    return Sources(
        model_vs_mujoco=found.get("model_vs_mujoco"),
        figures=found.get("figures"),
        robustness=tuple(studies),
        robustness_report=report_md,
        leg_mass=found.get("leg_mass"),
        searched=tuple(searched),
    )


# --------------------------------------------------------------------------------------------
# the page's content
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Check:
    """One row of the summary table.

    Attributes:
        section: the section it belongs to (anchor of its details).
        name: what is checked.
        value: the measured value, formatted.
        tolerance: the bound (or the criterion, for a claim).
        status: ``"pass"``, ``"fail"``, or a claim's verdict (``"holds"``, ``"does not
            hold"``, ``"not reproduced with these gains"``, ``"not run"``).
        compared: what it was compared against.
        figure: title of the figure that shows it ("" if none).
    """

    section: str
    name: str
    value: str
    tolerance: str
    status: str
    compared: str
    figure: str = ""

    @property
    def css(self) -> str:
        """CSS class of the status cell."""
        if self.status in ("pass", "holds"):
            return "ok"
        if self.status in ("fail", "does not hold"):
            return "bad"
        return "warn"


@dataclass(frozen=True)
class Figure:
    """An image of the page: title, source file and its ``data:`` URI."""

    title: str
    path: str
    uri: str


#: A report table: its title, the column headers, the rows (cells as text).
_Table = tuple[str, tuple[str, ...], tuple[tuple[str, ...], ...]]


@dataclass(frozen=True)
class Section:
    """A section: title, anchor, paragraphs, tables (header, rows), figures and the command
    that regenerates its results."""

    title: str
    anchor: str
    source: str
    regenerate: str
    paragraphs: tuple[str, ...] = ()
    tables: tuple[_Table, ...] = ()
    figures: tuple[Figure, ...] = ()


@dataclass(frozen=True)
class Report:
    """The whole page: summary checks, sections, environment and what was not found."""

    checks: tuple[Check, ...]
    sections: tuple[Section, ...]
    environment: tuple[tuple[str, str], ...]
    missing: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()


def _uri(path: Path) -> str:
    mime = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg"}.get(
        path.suffix.lower(), "application/octet-stream"
    )
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _figure(path: Path, title: str) -> Figure:
    return Figure(title, str(path), _uri(path))


def _g(v: float, digits: int = 3) -> str:
    if v is None:
        return "-"
    v = float(v)
    if not math.isfinite(v):
        return "inf" if v > 0 else "nan"
    return f"{v:.{digits}g}"


def _pass(value: float, bound: float) -> str:
    return "pass" if math.isfinite(value) and value < bound else "fail"


def _model_vs_mujoco(d: Path) -> tuple[list[Check], Section]:
    res = json.loads((d / "results.json").read_text(encoding="utf-8"))
    sec = "Analytic model vs MuJoCo"
    vs = f"MuJoCo {res.get('mujoco', '?')} (mj_forward / mj_inverse / mj_jacSite) on 200 random states"
    # bounds: tests/test_model_vs_mujoco.py (each with its reason there)
    rows = [
        ("kinematics: leg-tip sites vs analytic B_i (m)", res["kinematics"]["site_vs_B"], 1e-12),
        ("kinematics: loop gap after set_state (m)", res["kinematics"]["loop_gap"], 1e-12),
        ("kinematics: Newton FK vs MuJoCo's pose (m)", res["kinematics"]["fk_vs_pose"], 1e-9),
        ("Jacobian N vs MuJoCo's null space", res["jacobians"]["N"], 1e-10),
        ("forward dynamics, max relative error", res["dynamics"]["forward"]["max"], 1e-8),
        ("rigid-loop solve from MuJoCo's M, max rel.", res["dynamics"]["rigid"]["max"], 1e-9),
        ("inverse dynamics, max relative error", res["dynamics"]["inverse"]["max"], 5e-9),
        ("gravity at rest, max relative error", res["dynamics"]["gravity"]["max"], 1e-12),
    ]
    ol = res.get("open_loop", {}).get("RK4 dt=0.001")
    checks = [
        Check(sec, name, _g(v), f"< {_g(b)}", _pass(v, b), vs, "dynamics" if i >= 4 else "")
        for i, (name, v, b) in enumerate(rows)
    ]
    if ol:
        checks.append(
            Check(
                sec,
                "open loop 1 s, RK4 1 ms: max pose error",
                _g(ol["max_pose_err"]),
                "< 1e-08",
                _pass(ol["max_pose_err"], 1e-8),
                "massless-leg model integrated with DOP853 (rtol 1e-12)",
                "open-loop pose error",
            )
        )
    table_ol = tuple(
        (k, _g(v["max_pose_err"]), _g(v["max_loop_gap"]), str(v["warnings"]))
        for k, v in res.get("open_loop", {}).items()
    )
    figs = [
        (d / "dynamics.png", "dynamics"),
        (d / "open_loop_pose.png", "open-loop pose error"),
        (d / "open_loop_loops.png", "open-loop loop gaps"),
        (d / "leg_mass.png", "model error vs leg mass"),
    ]
    section = Section(
        sec,
        "model",
        str(d),
        "python validate/model_vs_mujoco.py --out docs/model_vs_mujoco",
        (
            (
                f"Parameters {res.get('params')}; MuJoCo settings {res.get('settings')}. Tolerances "
                "are those of tests/test_model_vs_mujoco.py (each a few times the measured floor, "
                "the 1e-8 kg leg inertia)."
            ),
        ),
        (
            (
                "Checks",
                ("quantity", "measured", "tolerance", "status"),
                tuple((c.name, c.value, c.tolerance, c.status) for c in checks),
            ),
            (
                "Open-loop trajectories (1 s) per integrator",
                ("integrator", "max pose error", "max loop gap (m)", "warnings"),
                table_ol,
            ),
        ),
        tuple(_figure(p, t) for p, t in figs if p.exists()),
    )
    return checks, section


def _pipe_table(text: str, heading: str) -> tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]:
    """The first Markdown pipe table after ``heading`` in ``text`` (header, rows)."""
    at = text.find(heading)
    if at < 0:
        return (), ()
    lines = text[at:].splitlines()
    rows: list[list[str]] = []
    for line in lines[1:]:
        if line.startswith("|"):
            cells = [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                rows.append(cells)
        elif rows:
            break
    if not rows:
        return (), ()
    return tuple(rows[0]), tuple(tuple(r) for r in rows[1:])


def _bare_scenes() -> tuple[list[Check], Section] | None:
    from rps3_mj.mj.loader import MODEL_DIR  # the shipped models (wheel) or the checkout's

    readme = Path(MODEL_DIR) / "README.md"
    if not readme.exists():
        return None
    text = readme.read_text(encoding="utf-8")
    header, rows = _pipe_table(text, "## What a bare XML load gives")
    if not rows:
        return None
    sec = "Bare-scene checks"
    checks = [
        Check(
            sec,
            f"{r[0]}: opened bare vs rps3_mj.mjmodel.load()",
            r[1],
            "documented (no bound: a bare load is not the validated model)",
            "reported",
            "the same scene through load() (stiffened loops, full-precision geometry)",
        )
        for r in rows
    ]
    section = Section(
        sec,
        "bare",
        f"{readme} (shipped with the package)",
        "python validate/make_models.py --measure  (pinned by tests/test_models_bare.py, "
        "tests/test_bare_load_claims.py)",
        (
            (
                "What MuJoCo's own loader (mujoco.MjModel.from_xml_path, the viewer) gives for the "
                "shipped scenes, against the package's load(). Max over 5 seeds; loop gap = the "
                "largest tip-to-ball-site distance over all steps and legs."
            ),
        ),
        (("Bare XML load vs load()", header, rows),),
    )
    return checks, section


_FIGURES = (
    ("fig04_phi_tracking", "Fig. 4: phi tracking"),
    ("fig05_theta_tracking", "Fig. 5: theta tracking"),
    ("fig06_z_tracking", "Fig. 6: Zc tracking"),
    ("fig07_force_leg1", "Fig. 7: force, leg 1"),
    ("fig08_force_leg2", "Fig. 8: force, leg 2"),
    ("fig09_force_leg3", "Fig. 9: force, leg 3"),
    ("fig10_phi_error_step", "Fig. 10: phi error, step"),
    ("fig11_theta_error_step", "Fig. 11: theta error, step"),
    ("fig12_z_error_step", "Fig. 12: Zc error, step"),
    ("fig13_phi_error_sine", "Fig. 13: phi error, sine"),
    ("fig14_theta_error_sine", "Fig. 14: theta error, sine"),
    ("fig15_z_error_sine", "Fig. 15: Zc error, sine"),
    ("fig16_phi_error_uncertain", "Fig. 16: phi error, uncertain"),
    ("fig17_theta_error_uncertain", "Fig. 17: theta error, uncertain"),
    ("fig18_z_error_uncertain", "Fig. 18: Zc error, uncertain"),
    ("extra_switching_force", "switching functions (g)"),
    ("extra_uncertainty_breakdown", "uncertainty breakdown (f', f'')"),
    ("extra_encoder_bias", "encoder FK bias (f, encoders)"),
)

#: Figure of each claim family (the first letter of the claim id).
_CLAIM_FIGURE = {
    "a": "Figs. 4-6",
    "b": "Figs. 4-6",
    "c": "Figs. 7-9",
    "d": "Figs. 10-12",
    "e": "Figs. 13-15",
    "f": "Figs. 16-18",
    "g": "switching functions (g)",
    "i": "Figs. 12-15",
}


def _plants_agree(rows: list[dict]) -> tuple[float, str] | None:
    """Largest relative difference MuJoCo vs analytic over the metrics of the runs both plants
    have (pose sensing), values above 1e-8 in magnitude (steady means near 0 are compared in
    absolute terms in docs/paper_reproduction.md)."""
    keys = ("rms_steady", "peak_steady", "rms", "reach_s", "peak_force_N", "rms_force_N")
    by: dict[tuple[Any, Any], dict[Any, Any]] = {}
    for r in rows:
        if r.get("sensor") == "pose":
            by.setdefault((r["scenario"], r["controller"]), {})[r["plant"]] = r
    worst, where = 0.0, ""
    for key, v in by.items():
        if "mujoco" not in v or "analytic" not in v:
            continue
        a, b = v["mujoco"], v["analytic"]
        for col in a:
            if not col.startswith(keys):
                continue
            try:
                x, y = float(a[col]), float(b[col])
            except ValueError:
                continue
            if math.isfinite(x) and math.isfinite(y) and abs(y) > 1e-8:
                rel = abs(x / y - 1.0)
                if rel > worst:
                    worst, where = rel, f"{key[0]} {key[1]} {col}"
    return (worst, where) if where else None


def _paper(d: Path) -> tuple[list[Check], Section]:
    claims = json.loads((d / "claims.json").read_text(encoding="utf-8"))
    table = read_csv(d / "metrics.csv")
    rows = [dict(zip(table.header, r, strict=True)) for r in table.rows]
    sec = "The paper's figures and claims"
    checks = []
    agree = _plants_agree(rows)
    if agree is not None:
        checks.append(
            Check(
                sec,
                "MuJoCo plant vs analytic plant, every metric of every pose-sensing run",
                f"{agree[0]:.2g} (worst: {agree[1]})",
                "< 0.01 relative",
                _pass(agree[0], 1e-2),
                "the same case on the analytic reduced model (RK4, 1 ms)",
            )
        )
    for c in claims:
        crit = (
            c["statement"].split("Criterion:")[-1].strip() if "Criterion" in c["statement"] else ""
        )
        checks.append(
            Check(
                sec,
                f"claim {c['claim']} ({c.get('source', 'paper')}, {c['plant']})",
                c["detail"].split(". ")[0][:160],
                crit[:200],
                c["verdict"],
                "the paper's statement (Shahidi et al. 2017)"
                if c.get("source", "paper") == "paper"
                else "an extension of the paper's statement",
                _CLAIM_FIGURE.get(c["claim"][0], ""),
            )
        )
    claim_rows = tuple(
        (
            c["claim"],
            c.get("source", "paper"),
            c["plant"],
            c["verdict"] + (" (the method, not the gains)" if c.get("failure") == "method" else ""),
            c["detail"],
            c["statement"],
        )
        for c in claims
    )
    figs = [(d / f"{name}.png", title) for name, title in _FIGURES]
    section = Section(
        sec,
        "paper",
        str(d),
        "python validate/paper_figures.py --out docs/figures --plant both",
        (
            (
                "Figures: MuJoCo plant, SMC solid blue, FL dash-dot red. Each claim row says "
                "whether it is the paper's statement or an extension, and for a claim that does "
                "not hold whether that is about the method or the chosen gains ('not reproduced "
                "with these gains')."
            ),
        ),
        (
            (
                "Claims",
                ("claim", "source", "plant", "verdict", "measured", "claim and criterion"),
                claim_rows,
            ),
        ),
        tuple(_figure(p, t) for p, t in figs if p.exists()),
    )
    return checks, section


def _robustness(studies: Sequence[Path], report_md: Path | None) -> tuple[list[Check], Section]:
    sec = "Robustness studies (Monte Carlo)"
    checks: list[Check] = []
    tables: list[_Table] = []
    figs: list[Figure] = []
    for d in studies:
        study_checks, table, study_figs = _robustness_study(d, sec)
        checks += study_checks
        tables.append(table)
        figs += study_figs
    paragraph = (
        "Success rates with 95% Wilson intervals; a level whose runs are all identical is "
        "deterministic and has no interval. Medians and percentiles by numpy.quantile. Force "
        "TV: total variation of the leg forces per second over the steady window, and the "
        "share of their power above 20 Hz (definitions: the reference's page on effort). "
        "Each table is recomputed here from the study's summary.csv."
    )
    if report_md is not None:
        claims = _claim_levels(report_md)
        if claims is not None:
            tables.append(claims)
        wc = report_md.parent / "worst_case.json"
        if wc.exists():
            wc_checks, table = _worst_case(wc, sec)
            tables.append(table)
            checks += wc_checks
    section = Section(
        sec,
        "robustness",
        ", ".join(str(d) for d in studies),
        "python validate/robustness.py --out docs/robustness --draws 1000 --duration 10 "
        "--mujoco-draws 100 --worst-case   (reports only, from the summary.csv: add "
        "--report-only)",
        (paragraph,),
        tuple(tables),
        tuple(figs),
    )
    return checks, section


def _robustness_study(d: Path, sec: str) -> tuple[list[Check], _Table, list[Figure]]:
    """One study folder: its table recomputed from summary.csv, the SMC check, its figures."""
    from rps3_mj.studies.robustness.spec import load_spec, parse_spec
    from rps3_mj.studies.robustness.summary import group_stats, read_summary

    if (d / "spec.toml").exists():
        spec = load_spec(d / "spec.toml")
    else:
        spec = parse_spec(json.loads((d / "spec.json").read_text(encoding="utf-8"))["raw"])
    stats = group_stats(spec, read_summary(d / "summary.csv"))
    t_rows = tuple(
        (
            ", ".join(f"{k} = {v}" for k, v in g.grid_values.items()) or "-",
            g.controller.upper(),
            str(g.n),
            str(g.diverged),
            "-" if math.isnan(g.rate) else g.success_text,
            " / ".join(_g(v * 1e3) for v in g.rms_median),
            " / ".join(_g(v * 1e3) for v in g.rms_p95),
            " / ".join(
                "-" if not math.isfinite(v) else _g(v)
                for v in (g.chattering_median, g.hf_share_median)
            ),
        )
        for g in stats
    )
    table = (
        f"Study {spec.name} ({spec.n_runs} runs, {spec.points[0].plant_name} plant)",
        (
            "grid point",
            "controller",
            "runs",
            "diverged",
            "success (95% CI)",
            "median steady RMS (mrad/mrad/mm)",
            "p95 steady RMS",
            "median force TV (N/s) / >20 Hz share",
        ),
        t_rows,
    )
    checks = []
    smc = [g for g in stats if g.controller == "smc" and not math.isnan(g.rate)]
    if smc:
        worst = min(smc, key=lambda g: g.rate)
        checks.append(
            Check(
                sec,
                f"study {spec.name}: SMC success rate, lowest level",
                f"{worst.success_text} at {worst.grid_values}",
                "reported (a probability, not a pass/fail bound)",
                "reported",
                "the band (2 mrad, 2 mrad, 1 mm) over the second half of each run",
                f"{spec.name}: success rate",
            )
        )
    figs = [
        _figure(name, f"{spec.name}: {name.stem.replace('_', ' ')}")
        for name in (sorted((d / "figures").glob("*.png")) if (d / "figures").is_dir() else ())
    ]
    return checks, table, figs


def _claim_levels(report_md: Path) -> _Table | None:
    """The "where each claim holds" list of a robustness report.md as a table, if it has one."""
    text = report_md.read_text(encoding="utf-8")
    block = text.split("## Where each claim holds and where it breaks", 1)
    if len(block) != 2:
        return None
    items = [
        ln[2:].replace("**", "")
        for ln in block[1].split("\n## ", 1)[0].splitlines()
        if ln.startswith("- ")
    ]
    return (
        "Where each claim holds (report.md)",
        ("verdict per level",),
        tuple((i,) for i in items),
    )


def _worst_case(wc: Path, sec: str) -> tuple[list[Check], _Table]:
    """The worst-case search's results (worst_case.json): a table and a check per level and
    controller."""
    found = json.loads(wc.read_text(encoding="utf-8"))
    table = (
        "Worst case over the uncertainty box (corners + differential evolution)",
        (
            "level",
            "controller",
            "worst peak steady error / band",
            "at (controller model error)",
            "runs",
            "Monte Carlo's worst",
            "Monte Carlo as bad",
        ),
        tuple(
            (
                w["level"],
                w["controller"].upper(),
                _g(w["badness"]),
                ", ".join(f"{k} {100 * v:+.1f}%" for k, v in w["mismatch"].items()),
                str(w["runs"]),
                f"{_g(w['mc_badness'])} ({w['mc_n']} draws)",
                "yes" if w["mc_as_bad"] else "no",
            )
            for w in found
        ),
    )
    checks = [
        Check(
            sec,
            f"worst case {w['level']}, {w['controller'].upper()}: peak steady error / band",
            f"{_g(w['badness'])} (Monte Carlo's worst {_g(w['mc_badness'])})",
            "reported (<= 1: inside the band)",
            "reported",
            "the box's 16 corners and a differential-evolution search over it",
        )
        for w in found
    ]
    return checks, table


def _leg_mass(d: Path) -> tuple[list[Check], Section]:
    res = json.loads((d / "leg_mass.json").read_text(encoding="utf-8"))
    sec = "Legs with mass"
    checks: list[Check] = []
    tables: list[_Table] = []
    lv = d / "legs_vs_mujoco.csv"
    if lv.exists():
        t = read_csv(lv)
        rows = [dict(zip(t.header, r, strict=True)) for r in t.rows]
        for r in rows:
            v = float(r["forward_max"])
            checks.append(
                Check(
                    sec,
                    f"legged model vs MuJoCo, leg mass {r['leg_mass_kg']} kg: forward dynamics max rel.",
                    _g(v),
                    "< 1e-08",
                    _pass(v, 1e-8),  # the bound of tests/test_legs.py
                    f"mj_forward on {r['states']} random states (physical legs)",
                )
            )
        tables.append(
            (
                "Legged model vs MuJoCo (legs_vs_mujoco.csv)",
                tuple(t.header),
                tuple(tuple(_g(float(c)) for c in r) for r in t.rows),
            )
        )
    for model in ("massless", "legs"):
        lim = res.get(f"band_limit_{model}_model", {})
        for ctrl, v in lim.items():
            m = v.get("first_failing_mass_kg")
            checks.append(
                Check(
                    sec,
                    f"{ctrl.upper()} with the {model} model: first leg mass leaving the band",
                    "none up to 3 kg" if m is None else f"{m} kg",
                    "reported",
                    "reported",
                    "the band (2 mrad, 2 mrad, 1 mm) on MuJoCo with legs of that mass",
                    "leg mass study",
                )
            )
    study_rows = tuple(
        (
            _g(r["mass_kg"]),
            r["controller"].upper(),
            r["model"],
            r["status"],
            " / ".join(_g(v * 1e3) for v in r["rms_steady"]),
            _g(r["peak_force"], 4),
            "yes" if r["meets_band"] else "no",
        )
        for r in res.get("rows", [])
    )
    tables.append(
        (
            "Closed loop with legs of mass m (leg_mass.json)",
            (
                "leg mass (kg)",
                "controller",
                "model",
                "status",
                "steady RMS (mrad/mrad/mm)",
                "peak F (N)",
                "in band",
            ),
            study_rows,
        )
    )
    figs = [_figure(p, "leg mass study") for p in [d / "leg_mass.png"] if p.exists()]
    section = Section(
        sec,
        "legs",
        str(d),
        "python validate/leg_mass_study.py --out docs/leg_mass; "
        "python validate/legs_vs_mujoco.py --out docs/leg_mass",
        ("Tolerance of the legged model vs MuJoCo: tests/test_legs.py (< 1e-8 relative).",),
        tuple(tables),
        tuple(figs),
    )
    return checks, section


def environment() -> tuple[tuple[str, str], ...]:
    """Versions and machine of this run: package, Python, MuJoCo, numpy, numba, scipy, CPU."""

    def ver(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        ("rps3_mj", ver("rps3_mj")),
        ("Python", platform.python_version()),
        ("MuJoCo", ver("mujoco")),
        ("numpy", ver("numpy")),
        ("numba", ver("numba")),
        ("scipy", ver("scipy")),
        ("platform", platform.platform()),
        ("CPU", f"{cpu} ({os.cpu_count()} logical cores)"),
    )


def build_report(sources: Sources) -> Report:
    """The page's content from the folders found (a kind not found is listed as missing)."""
    checks: list[Check] = []
    sections: list[Section] = []
    missing = []
    parts: list[tuple[str, Any, Any]] = [  # name, its folder(s) (falsy: not found), reader
        ("model_vs_mujoco", sources.model_vs_mujoco, _model_vs_mujoco),
        ("bare scenes", True, lambda _: _bare_scenes()),
        ("figures", sources.figures, _paper),
        ("robustness", sources.robustness, lambda d: _robustness(d, sources.robustness_report)),
        ("leg_mass", sources.leg_mass, _leg_mass),
    ]
    for name, where, read in parts:
        got = read(where) if where else None
        if got is None:
            missing.append(name)
            continue
        c, s = got
        checks += c
        sections.append(s)
    return Report(
        tuple(checks),
        tuple(sections),
        environment(),
        tuple(missing),
        tuple(str(p) for p in sources.searched),
    )


def render_html(report: Report) -> str:
    """The page as one HTML string (Jinja2 template ``templates/report.html.j2``, autoescaped;
    images as ``data:`` URIs, styles inline)."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("rps3_mj.outputs", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
    )
    counts = {
        "pass": sum(c.status == "pass" for c in report.checks),
        "fail": sum(c.status == "fail" for c in report.checks),
    }
    return env.get_template("report.html.j2").render(report=report, counts=counts)


def write_report(path: str | os.PathLike[str], report: Report, *, overwrite: bool = False) -> Path:
    """Write :func:`render_html` ``(report)`` to ``path`` under a temporary name, then rename
    (:func:`rps3_mj.files.atomic_path`; ``overwrite=False`` never replaces a file)."""
    p = Path(path)
    html = render_html(report)
    with atomic_path(p, overwrite=overwrite) as tmp:
        tmp.write_text(html, encoding="utf-8")
    return p
