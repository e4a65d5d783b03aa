"""The architecture as a test: layers import downward only, the math never touches MuJoCo or
matplotlib, no private names cross modules, and importing the package has no side effects.

Layers, lowest first (a module may import its own layer and every lower one)::

    ground   rps3_mj.errors, rps3_mj.inputs, rps3_mj.files (atomic output)
    model    rps3_mj.model.*        (pure numpy; the package root rps3_mj/__init__.py too)
    mj       rps3_mj.mj.*           (MuJoCo ground truth)
    control  rps3_mj.control.*
    sim      rps3_mj.sim.*
    studies  rps3_mj.studies.*
    outputs  rps3_mj.outputs.*      (the only layer that imports matplotlib)
    cli      rps3_mj.cli.*
    faces    validate/*.py          (scripts: public API only)

The compatibility modules ``rps3_mj/<old name>.py`` forward to the new paths; each takes the
layer of the highest module it forwards to. ground, model and control never import mujoco.

The checker lives here (the test holds the oracle) and is itself tested on a synthetic package
with injected violations, so that a checker that sees nothing cannot pass.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "rps3_mj"

LAYERS = ("ground", "model", "mj", "control", "sim", "studies", "outputs", "cli", "faces")
RANK = {name: k for k, name in enumerate(LAYERS)}
_SUBPACKAGE_LAYER = {
    "model": "model",
    "mj": "mj",
    "control": "control",
    "sim": "sim",
    "studies": "studies",
    "outputs": "outputs",
    "cli": "cli",
}
#: ``public`` holds the table of public names (strings only, no imports of the package).
_GROUND = {"errors", "inputs", "files", "public"}
#: external packages by the lowest layer... that must NOT import them
NO_MUJOCO = {"ground", "model", "control"}
MATPLOTLIB_ONLY = {"outputs", "faces"}

#: Known violations in files other helpers own (issue 10), reported to the lead. Each entry is
#: (importing module, what it uses). The test fails on any violation not listed AND on a listed
#: one that is gone (remove it from here when you fix it).
KNOWN_PRIVATE: set[tuple[str, str]] = set()
#: (module, environment variable) set at import time.
KNOWN_ENVIRON: set[tuple[str, str]] = set()


# --------------------------------------------------------------------------------------------
# the checker
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Module:
    name: str  # dotted name, e.g. rps3_mj.model.kinematics (validate.x for scripts)
    path: Path
    tree: ast.Module

    @property
    def is_package(self) -> bool:
        return self.path.name == "__init__.py"


@dataclass(frozen=True)
class Edge:
    """One import statement: ``importer`` imports module ``target`` (name resolved), binding
    ``names`` from it (empty for ``import x``), at ``line``."""

    importer: str
    target: str
    names: tuple[str, ...]
    line: int


def collect(
    root: Path, package: str = PACKAGE, scripts: tuple[str, ...] = ("validate", "tests")
) -> dict[str, Module]:
    """Every module of ``root/package`` and of the script folders, parsed."""
    out: dict[str, Module] = {}
    for path in sorted((root / package).rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts.pop()
        name = ".".join(parts)
        out[name] = Module(name, path, ast.parse(path.read_text(encoding="utf-8"), str(path)))
    for folder in scripts:
        for path in sorted((root / folder).glob("*.py")):
            name = f"{folder}.{path.stem}"
            out[name] = Module(name, path, ast.parse(path.read_text(encoding="utf-8"), str(path)))
    return out


def _resolve_from(mod: Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.name.split(".")
    if not mod.is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def edges(modules: dict[str, Module]) -> list[Edge]:
    """Every import (top level and inside functions) of every module. ``from pkg import x``
    where ``pkg.x`` is a module counts as importing ``pkg.x``."""
    out: list[Edge] = []
    for mod in modules.values():
        for node in ast.walk(mod.tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    out.append(Edge(mod.name, alias.name, (), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                target = _resolve_from(mod, node)
                plain = []
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in modules:
                        out.append(Edge(mod.name, sub, (), node.lineno))
                    else:
                        plain.append(alias.name)
                if plain:
                    out.append(Edge(mod.name, target, tuple(plain), node.lineno))
    return out


def _internal(name: str, modules: dict[str, Module]) -> str | None:
    """The longest prefix of ``name`` that is one of ``modules`` (None: external)."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in modules:
            return cand
        parts.pop()
    return None


def _old_spelling_homes(name: str, modules: dict[str, Module]) -> list[str]:
    """The home modules ``rps3_mj/public.py`` (if the package has one) lists for ``name``."""
    table = modules.get(f"{PACKAGE}.public")
    if table is None:
        return []
    for node in ast.walk(table.tree):
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "OLD_SPELLINGS":
            value = node.value
            assert isinstance(value, ast.Dict)
            for k, v in zip(value.keys, value.values, strict=True):
                if isinstance(k, ast.Constant) and k.value == name and isinstance(v, ast.Dict):
                    return [h.value for h in v.keys if isinstance(h, ast.Constant)]
    return []


def layer_of(
    name: str, modules: dict[str, Module], es: list[Edge], _seen: frozenset[str] = frozenset()
) -> str:
    """The layer of module ``name``; a compatibility module takes the highest layer it
    imports."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return "faces"
    if len(parts) == 1:
        return "model"  # the package root: imported by every submodule, so it must stay low
    if parts[1] in _GROUND:
        return "ground"
    if parts[1] in _SUBPACKAGE_LAYER:
        return _SUBPACKAGE_LAYER[parts[1]]
    # compatibility module: the highest layer among its internal imports and the homes that
    # rps3_mj.public.OLD_SPELLINGS lists for it (it binds those at import through the table)
    best = "ground"
    for home in _old_spelling_homes(name, modules):
        lay = layer_of(home, modules, es, _seen | {name})
        if RANK[lay] > RANK[best]:
            best = lay
    for e in es:
        if e.importer == name:
            tgt = _internal(e.target, modules)
            if tgt is not None and tgt != name and tgt not in _seen:
                lay = layer_of(tgt, modules, es, _seen | {name})
                if RANK[lay] > RANK[best]:
                    best = lay
    return best


def layer_violations(modules: dict[str, Module]) -> list[str]:
    """Upward imports and forbidden external packages, one message each."""
    es = edges(modules)
    layers = {name: layer_of(name, modules, es) for name in modules}
    bad = []
    for e in es:
        src = layers[e.importer]
        top = e.target.split(".")[0]
        tgt = _internal(e.target, modules)
        where = f"{modules[e.importer].path.relative_to(ROOT) if ROOT in modules[e.importer].path.parents else modules[e.importer].path}:{e.line}"
        if tgt is not None and tgt != e.importer:
            dst = layers[tgt]
            if RANK[dst] > RANK[src]:
                bad.append(f"{where}: {e.importer} ({src}) imports {tgt} ({dst}): upward")
        if top == "mujoco" and src in NO_MUJOCO:
            bad.append(f"{where}: {e.importer} ({src}) imports mujoco")
        if top == "matplotlib" and src not in MATPLOTLIB_ONLY:
            bad.append(f"{where}: {e.importer} ({src}) imports matplotlib (only outputs may)")
    return bad


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(modules: dict[str, Module]) -> set[tuple[str, str]]:
    """(module, 'other.module._name') for every private name one module takes from another:
    ``from other import _name`` and ``alias._name`` where ``alias`` is an imported module."""
    out: set[tuple[str, str]] = set()
    for mod in modules.values():
        aliases: dict[str, str] = {}
        for node in ast.walk(mod.tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    tgt = _internal(a.name, modules)
                    if tgt is not None:
                        aliases[a.asname or a.name.split(".")[0]] = (
                            a.name if a.asname else a.name.split(".")[0]
                        )
            elif isinstance(node, ast.ImportFrom):
                target = _resolve_from(mod, node)
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in modules:
                        aliases[a.asname or a.name] = sub
                    elif _internal(target, modules) and _private(a.name) and target != mod.name:
                        out.add((mod.name, f"{target}.{a.name}"))
        for node in ast.walk(mod.tree):
            if isinstance(node, ast.Attribute) and _private(node.attr):
                chain = []
                v: ast.expr = node.value
                while isinstance(v, ast.Attribute):
                    chain.append(v.attr)
                    v = v.value
                if isinstance(v, ast.Name) and v.id in aliases:
                    target = ".".join([aliases[v.id]] + chain[::-1])
                    if _internal(target, modules) == target and target != mod.name:
                        out.add((mod.name, f"{target}.{node.attr}"))
    return out


_SIDE_EFFECT_PROBE = r"""
import io, json, os, sys, importlib, traceback
sys.path.insert(0, {root!r})
changes = []

class _Recording(type(os.environ)):
    def __setitem__(self, key, value):
        frame, who = sys._getframe(1), None
        while frame is not None:
            name = frame.f_globals.get("__name__", "")
            if frame.f_code.co_name == "<module>":
                # the innermost module body running; a third-party package's own doing
                # (e.g. mujoco setting PYOPENGL_PLATFORM) is not ours
                who = name if name.split(".")[0] == {package!r} else None
                break
            frame = frame.f_back
        if who is not None:
            changes.append([who, "environ", key])
        super().__setitem__(key, value)

os.environ.__class__ = _Recording
for key in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
    os.environ.pop(key, None)
for name in {modules!r}:
    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = io.StringIO(), io.StringIO()
    try:
        importlib.import_module(name)
    except Exception:
        printed = ""
        sys.stdout, sys.stderr = out, err
        changes.append([name, "error", traceback.format_exc(limit=2)])
        continue
    printed = sys.stdout.getvalue() + sys.stderr.getvalue()
    sys.stdout, sys.stderr = out, err
    if printed:
        changes.append([name, "printed", printed[:200]])
print(json.dumps(changes))
"""


def import_side_effects(
    root: Path, module_names: list[str], cwd: Path, package: str = PACKAGE
) -> set[tuple[str, str, str]]:
    """Import each module in a fresh interpreter (working directory ``cwd``, empty) with
    MUJOCO_GL unset; returns ``(module, kind, detail)`` for every environment variable set by
    a module's top-level code (kind ``environ``), any output printed on import (``printed``),
    import errors (``error``) and files created in the working directory (``file``, module
    ``?``)."""
    probe = _SIDE_EFFECT_PROBE.format(root=str(root), package=package, modules=module_names)
    cwd.mkdir(parents=True, exist_ok=True)
    before = set(cwd.iterdir())
    run = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    found = {tuple(c) for c in json.loads(run.stdout.strip().splitlines()[-1])}
    found |= {("?", "file", p.name) for p in set(cwd.iterdir()) - before}
    return found  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# the rules on this repository
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def repo() -> dict[str, Module]:
    return collect(ROOT)


def test_every_layer_is_known(repo: dict[str, Module]) -> None:
    es = edges(repo)
    for name in repo:
        parts = name.split(".")
        if (
            parts[0] == PACKAGE
            and len(parts) > 1
            and parts[1] not in _GROUND | set(_SUBPACKAGE_LAYER)
        ):
            # a compatibility module must forward to something
            forwards = _old_spelling_homes(name, repo) or [
                e.target for e in es if e.importer == name and e.target.startswith(PACKAGE + ".")
            ]
            assert forwards, f"{name} is neither a layer module nor a forwarder"


def test_imports_point_downward(repo: dict[str, Module]) -> None:
    assert layer_violations(repo) == []


def test_no_private_names_across_modules(repo: dict[str, Module]) -> None:
    found = private_uses(repo)
    assert found - KNOWN_PRIVATE == set(), "new private names used across modules"
    assert KNOWN_PRIVATE - found == set(), "fixed: remove these from KNOWN_PRIVATE"


def test_importing_the_package_has_no_side_effects(repo: dict[str, Module], tmp_path: Path) -> None:
    names = [n for n in repo if n.split(".")[0] == PACKAGE]
    found = import_side_effects(ROOT, names, tmp_path / "cwd")
    # a module that sets a variable only if unset (configure_gl) shows only when imported
    # first: every module whose source touches the environment again, each in a fresh process
    for name in names:
        if "environ" in repo[name].path.read_text(encoding="utf-8"):
            found |= import_side_effects(ROOT, [name], tmp_path / "cwd")
    errors = {f for f in found if f[1] == "error"}
    assert not errors, errors
    env = {(m, k) for m, kind, k in found if kind == "environ"}
    assert env - KNOWN_ENVIRON == set(), "new import-time os.environ changes"
    assert KNOWN_ENVIRON - env == set(), "fixed: remove these from KNOWN_ENVIRON"
    assert {f for f in found if f[1] in ("printed", "file")} == set()


def test_scripts_use_the_public_api_only(repo: dict[str, Module]) -> None:
    """validate/*.py are thin scripts: no private names of the package (checked above) and
    every script has a main(argv); a helper module that the scripts import (e.g. benchlib, the
    shared timing code of the bench scripts) is not a script."""
    scripts = {n: m for n, m in repo.items() if n.startswith("validate.")}
    helpers = {
        node.module
        for m in scripts.values()
        for node in ast.walk(m.tree)
        if isinstance(node, ast.ImportFrom) and node.module
    }
    for name, mod in scripts.items():
        if name.split(".", 1)[1] in helpers:
            continue
        funcs = {n.name for n in mod.tree.body if isinstance(n, ast.FunctionDef)}
        assert "main" in funcs, f"{name} has no main(argv)"


# --------------------------------------------------------------------------------------------
# the checker catches injected violations
# --------------------------------------------------------------------------------------------
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text), encoding="utf-8")


_CLEAN = {
    f"{PACKAGE}/__init__.py": "from rps3_mj.model.params import P\n",
    f"{PACKAGE}/errors.py": "class E(ValueError): pass\n",
    f"{PACKAGE}/inputs.py": "def vector(v): return v\n",
    f"{PACKAGE}/model/__init__.py": "",
    f"{PACKAGE}/model/params.py": "P = 1\ndef _hidden(): return 0\n",
    f"{PACKAGE}/model/kinematics.py": "from rps3_mj.inputs import vector\nfrom . import params\n",
    f"{PACKAGE}/mj/__init__.py": "",
    f"{PACKAGE}/mj/state.py": "import mujoco\nfrom rps3_mj.model import kinematics\n",
    f"{PACKAGE}/sim/__init__.py": "",
    f"{PACKAGE}/sim/loop.py": "from rps3_mj.mj.state import *\n",
    f"{PACKAGE}/outputs/__init__.py": "",
    f"{PACKAGE}/outputs/plots.py": "import matplotlib\n",
    f"{PACKAGE}/kinematics.py": "from rps3_mj.model.kinematics import *\n",
}


def test_checker_passes_a_clean_package(tmp_path: Path) -> None:
    _write(tmp_path, _CLEAN)
    mods = collect(tmp_path, scripts=())
    assert layer_violations(mods) == []
    assert private_uses(mods) == set()
    assert layer_of(f"{PACKAGE}.kinematics", mods, edges(mods)) == "model"


@pytest.mark.parametrize(
    "rel, text, expect",
    [
        # model importing the simulation: upward
        (f"{PACKAGE}/model/bad.py", "from rps3_mj.sim import loop\n", "upward"),
        # a lazy import inside a function counts too
        (f"{PACKAGE}/model/bad.py", "def f():\n    from rps3_mj.sim.loop import x\n", "upward"),
        # relative import resolving upward
        (f"{PACKAGE}/model/bad.py", "from ..sim import loop\n", "upward"),
        # the math touching MuJoCo / matplotlib
        (f"{PACKAGE}/model/bad.py", "import mujoco\n", "imports mujoco"),
        (f"{PACKAGE}/control/bad.py", "from mujoco import rollout\n", "imports mujoco"),
        (f"{PACKAGE}/sim/bad.py", "import matplotlib.pyplot as plt\n", "matplotlib"),
        # the package root pulling a high layer
        (f"{PACKAGE}/__init__.py", "from rps3_mj.sim import loop\n", "upward"),
        # a lower layer importing a compatibility module that forwards upward
        (f"{PACKAGE}/mj/bad.py", "from rps3_mj import simulate\n", "upward"),
    ],
)
def test_checker_catches_an_upward_import(tmp_path: Path, rel: str, text: str, expect: str) -> None:
    files = dict(_CLEAN)
    files[f"{PACKAGE}/simulate.py"] = "from rps3_mj.sim.loop import *\n"
    files[rel] = text
    _write(tmp_path, files)
    found = layer_violations(collect(tmp_path, scripts=()))
    assert any(expect in msg for msg in found), found


@pytest.mark.parametrize(
    "text",
    [
        "from rps3_mj.model.params import _hidden\n",
        "from . import params\nx = params._hidden()\n",
        "import rps3_mj.model.params\nx = rps3_mj.model.params._hidden()\n",
        "from rps3_mj.model import params as p\nx = p._hidden\n",
    ],
)
def test_checker_catches_a_private_name(tmp_path: Path, text: str) -> None:
    files = dict(_CLEAN)
    files[f"{PACKAGE}/model/bad.py"] = text
    _write(tmp_path, files)
    found = private_uses(collect(tmp_path, scripts=()))
    assert (f"{PACKAGE}.model.bad", f"{PACKAGE}.model.params._hidden") in found, found


def test_checker_catches_import_side_effects(tmp_path: Path) -> None:
    files = dict(_CLEAN)
    files[f"{PACKAGE}/model/params.py"] = "P = 1\n"
    files[f"{PACKAGE}/model/bad.py"] = (
        "import os\nos.environ.setdefault('MUJOCO_GL', 'egl')\n"
        "print('hello')\nopen('made_at_import.txt', 'w')\n"
    )
    files[f"{PACKAGE}/mj/state.py"] = "from rps3_mj.model import kinematics\n"
    _write(tmp_path, files)
    found = import_side_effects(
        tmp_path, [f"{PACKAGE}.model.params", f"{PACKAGE}.model.bad"], tmp_path / "cwd"
    )
    assert (f"{PACKAGE}.model.bad", "environ", "MUJOCO_GL") in found
    assert any(m == f"{PACKAGE}.model.bad" and kind == "printed" for m, kind, _ in found)
    assert ("?", "file", "made_at_import.txt") in found
    assert not any(m == f"{PACKAGE}.model.params" for m, _, _ in found)
