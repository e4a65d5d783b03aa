"""pyproject.toml lists every package of rps3_mj/ (plus the data package rps3_mj.models mapped
from the top-level models/ folder): a subpackage missing from the list would be absent from a
wheel while every editable-install test still passed."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_is_listed_for_the_wheel() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(cfg["setuptools"]["packages"])
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "rps3_mj").rglob("__init__.py")
    }
    assert on_disk - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    assert listed - on_disk == {"rps3_mj.models"}
    assert cfg["setuptools"]["package-dir"] == {"rps3_mj.models": "models"}
    assert (ROOT / "models" / "scene.xml").is_file()
