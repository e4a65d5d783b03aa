"""The built-in robustness studies of ``validate/robustness.py`` as specs: the paper's Table 1
uncertainty box at several scales, disturbances, and sensor noise (see :func:`study_raw`).

Each is a plain spec dict (:func:`study_raw`) that :func:`to_toml` writes as the TOML text
``rps3 sweep`` reads, and :func:`study_spec` parses (checking that the text reads back as the
same dict).
"""

from __future__ import annotations

import tomllib
from typing import Any

from rps3_mj.studies.robustness.spec import StudySpec, parse_spec

__all__ = ["STUDIES", "TABLE1", "study_raw", "study_spec", "table1_box", "to_toml"]

#: Table 1: uncertain / nominal - 1 (R, r, m_p, inertias).
TABLE1 = {"R": 0.35 / 0.4 - 1, "r": 0.25 / 0.3 - 1, "m_p": 45 / 50 - 1, "I": 4.5 / 5 - 1}
#: The built-in studies, in the order they run.
STUDIES = ("uncertainty", "uncertainty_mujoco", "disturbance", "sensing_pose", "sensing_encoders")


# --------------------------------------------------------------------------------------------
def table1_box() -> dict:
    """The mismatch table of Table 1's box: a uniform relative error within each deviation."""
    return {k: {"dist": "uniform", "spread": round(abs(v), 6)} for k, v in TABLE1.items()}


def study_raw(
    name: str,
    *,
    draws: int,
    duration: float,
    mujoco_draws: int,
    seed: int = 2017,
    disturbance_draws: int | None = None,
    pose_draws: int | None = None,
    encoder_draws: int | None = None,
) -> dict:
    """The spec dict of a built-in study (``draws`` per uncertainty level; the other studies'
    draws per grid point default to draws / 10 (disturbance, pose noise) and draws / 25
    (encoder noise: its runs go through the batched general loop and a forward kinematics
    per run and step, ~40x an analytic pose run))."""
    base = {
        "name": name,
        "scenario": "nominal",
        "controllers": ["smc", "fl"],
        "plant": "analytic",
        "duration": duration,
        "samples": draws,
        "seed": seed,
    }
    if name == "uncertainty":
        return {
            "study": base,
            "mismatch": table1_box(),
            "grid": {"mismatch.scale": [0.0, 0.5, 1.0, 1.5, 2.0]},
        }
    if name == "uncertainty_mujoco":
        return {
            "study": dict(base, plant="mujoco", samples=mujoco_draws),
            "mismatch": table1_box(),
            "grid": {"mismatch.scale": [1.0, 2.0]},
        }
    if name == "disturbance":
        onset = min(2.0, duration / 3.0)
        n = disturbance_draws if disturbance_draws is not None else max(1, draws // 10)
        return {
            "study": dict(base, samples=n),
            "mismatch": table1_box(),
            "disturbance": {"frequency": 1.0, "onset": round(onset, 3)},
            "grid": {
                "disturbance.kind": ["step", "sine"],
                "disturbance.amplitude": [0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0],
            },
        }
    if name == "sensing_pose":
        n = pose_draws if pose_draws is not None else max(1, draws // 10)
        return {
            "study": dict(base, samples=n, sensor="pose"),
            "mismatch": table1_box(),
            "grid": {"mismatch.scale": [0.0, 1.0], "noise.pose_std": [0.0, 1e-5, 1e-4, 1e-3]},
        }
    if name == "sensing_encoders":
        n = encoder_draws if encoder_draws is not None else max(1, draws // 25)
        return {
            "study": dict(base, samples=n, sensor="encoders"),
            "mismatch": table1_box(),
            "grid": {"mismatch.scale": [0.0, 1.0], "noise.encoder_std": [0.0, 1e-6, 1e-5, 1e-4]},
        }
    raise ValueError(f"unknown study {name!r}; expected one of {', '.join(STUDIES)}")


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(raw: dict, header: str = "") -> str:
    """A spec dict as TOML text (tables of scalars, lists and inline tables)."""
    lines = [f"# {line}" for line in header.splitlines()]
    for section, table in raw.items():
        lines += ["", f"[{section}]"]
        for k, v in table.items():
            key = f'"{k}"' if "." in k else k
            lines.append(f"{key} = {_toml_value(v)}")
    return "\n".join(lines).lstrip("\n") + "\n"


def study_spec(name: str, **kw: Any) -> StudySpec:
    """The built-in study ``name`` (keywords of :func:`study_raw`), with its TOML text.

    Raises:
        ValueError: unknown name, or the TOML text does not read back as the spec.
    """
    raw = study_raw(name, **kw)
    text = to_toml(raw, f"built-in study '{name}' of validate/robustness.py")
    if tomllib.loads(text) != raw:
        raise ValueError(f"study {name!r}: its TOML text does not read back as the spec")
    return parse_spec(tomllib.loads(text), text=text)
