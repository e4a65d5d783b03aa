"""One spelling per concept: one home per public object, the old (0.1) spellings through the
one table of rps3_mj.public (issue 18 item 6), and the shared input checks of rps3_mj.inputs."""

from __future__ import annotations

import ast
import importlib
import json
import pkgutil
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import rps3_mj
from rps3_mj import Params, inputs, public
from rps3_mj.mj import builder
from rps3_mj.model.kinematics import X_INDEX, X_NAMES
from rps3_mj.sim.scenario import Disturbance, DisturbanceKind
from rps3_mj.studies import scenarios


def test_axis_names() -> None:
    assert X_NAMES == ("phi", "theta", "Zc") and len(X_NAMES) == len(X_INDEX)


def test_disturbance_kind_is_an_enum_and_strings_still_work() -> None:
    d = Disturbance("step", amplitude=100.0, onset=2.0)
    assert d.kind is DisturbanceKind.STEP and d.kind == "step"
    assert d == Disturbance(DisturbanceKind.STEP, amplitude=100.0, onset=2.0)
    assert Disturbance().kind is DisturbanceKind.NONE
    np.testing.assert_array_equal(d(2.5), [100.0, 100.0, 100.0])
    assert json.loads(json.dumps(d.to_dict()))["kind"] == "step"
    with pytest.raises(ValueError, match=r"Disturbance\.kind must be 'none', 'step' or 'sine'"):
        Disturbance("ramp")


def test_scenario_to_dict() -> None:
    sc = scenarios.get("step")
    assert sc.to_dict()["disturbance"] == {
        "kind": "step",
        "amplitude_N": 100.0,
        "frequency_hz": 0.0,
        "onset_s": 2.0,
        "channel": [1.0, 1.0, 1.0],
    }


@pytest.mark.parametrize(
    "value, n, match",
    [
        (np.zeros((2, 4)), 3, r"trailing dimension of x must be 3, got shape \(2, 4\)"),
        (3.0, 3, "trailing dimension of x must be 3"),
        # plain words, no numpy reprs (issue 9)
        ([[0.0, np.nan, 0.0]], 3, r"x must be finite; x\[0, 1\] is nan$"),
    ],
)
def test_batch_rejects(value, n: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        inputs.batch(value, n, "x")


def test_batch_and_same_batch_accept_broadcasting() -> None:
    a = inputs.batch(np.zeros((4, 1, 6)), 6, "q")
    b = inputs.batch(np.zeros((5, 3)), 3, "S")
    inputs.same_batch(a, b, "q", "S")  # (4, 1) and (5,) broadcast
    with pytest.raises(ValueError, match=r"batch shapes of q \(4, 2\) and S \(3,\)"):
        inputs.same_batch(np.zeros((4, 2, 6)), np.zeros((3, 3)), "q", "S")


def test_per_axis() -> None:
    assert inputs.per_axis(2, "kp") == (2.0, 2.0, 2.0)
    assert inputs.per_axis([1, 2, 3], "kp", positive=True) == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match=r"kp must be a scalar or 3 values .* shape \(2,\)"):
        inputs.per_axis([1, 2], "kp")
    with pytest.raises(ValueError, match=r"kp must be finite and > 0 per axis, got \[1.0, 0.0"):
        inputs.per_axis([1, 0, 3], "kp", positive=True)
    assert inputs.per_axis([1, 0, -3], "offset") == (1.0, 0.0, -3.0)


def test_shaped() -> None:
    assert inputs.shaped(np.zeros((7, 3)), (None, 3), "F").shape == (7, 3)
    with pytest.raises(ValueError, match=r"F must have shape \(n, 3\), got \(7, 2\)"):
        inputs.shaped(np.zeros((7, 2)), (None, 3), "F")
    with pytest.raises(ValueError, match="F must be finite"):
        inputs.shaped([[np.inf, 0, 0]], (None, 3), "F", finite=True)


def test_controllers_and_references_have_to_dict() -> None:
    sc = scenarios.get("nominal")
    for obj in (sc.controller("smc"), sc.controller("fl"), sc.reference):
        assert json.loads(json.dumps(obj.to_dict())) == obj.to_dict()
    assert sc.controller("fl").to_dict()["controller"] == "fl"


def test_home_pose_once() -> None:
    """One home pose, in the lower layer; the MuJoCo home keyframe is that pose at HOME_HEIGHT."""
    from rps3_mj.model import kinematics as kin

    assert not hasattr(builder, "home_pose")
    np.testing.assert_array_equal(kin.home_pose(Params(), 0.45), [0.0, 0.0, 0.45, 0, 0, 0])
    assert kin.home_pose(Params())[2] == builder.HOME_HEIGHT


# --------------------------------------------------------------------------------------------
# the public face (issue 18 item 6): one home per object, the old spellings through one table
# --------------------------------------------------------------------------------------------
ROOT_DIR = Path(__file__).resolve().parents[1]
#: top-level modules that are layer modules, not old spellings
_GROUND = {"errors", "inputs", "files", "public"}
#: documents whose spellings are a contract (acceptance tests outside this repo call them)
DOCS = ("README.md", "models/README.md", *sorted(p.as_posix() for p in Path("docs").rglob("*.md")))


def _docs() -> dict[str, str]:
    return {d: (ROOT_DIR / d).read_text(encoding="utf-8") for d in DOCS if (ROOT_DIR / d).exists()}


def _is_constant(obj: object) -> bool:
    return isinstance(obj, (str, int, float, tuple, frozenset, dict)) and not isinstance(obj, type)


def test_top_level_modules_are_layers_or_old_spellings() -> None:
    """A new top-level module is either a ground module or a row of the table: no forwarder
    outside it (today's 13 blanket forwarders were the reason for this test)."""
    # __init__ and __main__ (``python -m rps3_mj``, exports nothing: the next test) aside
    top = {p.stem for p in (ROOT_DIR / "rps3_mj").glob("*.py")} - {"__init__", "__main__"}
    old = {m.split(".")[1] for m in public.OLD_SPELLINGS}
    assert top - _GROUND == old


@pytest.mark.parametrize("old", sorted(public.OLD_SPELLINGS))
def test_old_spelling_exports_exactly_its_row(old: str) -> None:
    mod = importlib.import_module(old)
    assert not hasattr(mod, "__getattr__"), f"{old} forwards attributes on access"
    bound = {k for k in vars(mod) if not (k.startswith("__") and k.endswith("__"))}
    listed = {n for names in public.OLD_SPELLINGS[old].values() for n in names}
    assert bound == listed == set(mod.__all__), f"{old}: {sorted(bound ^ listed)}"
    for home, names in public.OLD_SPELLINGS[old].items():
        for n in names:
            assert n in importlib.import_module(home).__all__, f"{home}.{n} is not public"
            assert getattr(mod, n) is getattr(importlib.import_module(home), n)
    with pytest.raises(AttributeError):
        mod._private_name_that_forwarding_would_find


def test_the_checks_see_a_blanket_forwarder(tmp_path: Path) -> None:
    """The row test fails on today's template (a module-level __getattr__ and a star import)."""
    (tmp_path / "fwd.py").write_text(
        "from rps3_mj.model.kinematics import *\n"
        "def __getattr__(name):\n"
        "    import rps3_mj.model.kinematics as k\n"
        "    return getattr(k, name)\n"
    )
    sys.path.insert(0, str(tmp_path))
    try:
        fwd = importlib.import_module("fwd")
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("fwd", None)
    assert hasattr(fwd, "__getattr__") and fwd._pose  # the old forwarding reached private names


def test_one_home_per_public_object() -> None:
    """Each public object is in the ``__all__`` of exactly one public module, its home; a
    function or class is defined there (the root names: in errors / model.params / model.legs).
    Every module of the package is public, a layer package exporting nothing, an old spelling,
    or defines root names."""
    homes: dict[object, list[str]] = {}
    for name in public.MODULES:
        mod = importlib.import_module(name)
        assert "__all__" in vars(mod), f"{name} has no explicit __all__"
        for n in mod.__all__:
            assert not n.startswith("_"), f"{name}.__all__ lists the private {n}"
            obj = getattr(mod, n)
            key: object = (name, n) if _is_constant(obj) else id(obj)
            homes.setdefault(key, []).append(f"{name}.{n}")
            if isinstance(obj, (type, types.FunctionType)) and name != "rps3_mj":
                assert obj.__module__ == name, f"{name}.{n} is defined in {obj.__module__}"
    shared = {k: v for k, v in homes.items() if len(v) > 1}
    assert not shared, f"objects exported by more than one module: {sorted(shared.values())}"
    assert sorted(rps3_mj.__all__) == sorted(public.ROOT)
    known = (
        set(public.MODULES) | set(public.OLD_SPELLINGS) | {"rps3_mj.errors", "rps3_mj.model.params"}
    )
    for info in pkgutil.walk_packages(rps3_mj.__path__, "rps3_mj."):
        if info.name in known:
            continue
        mod = importlib.import_module(info.name)
        runnable = info.name == "rps3_mj.__main__"  # python -m rps3_mj: no names of its own
        assert (info.ispkg or runnable) and mod.__all__ == [], (
            f"{info.name}: not in rps3_mj.public.MODULES"
        )


_DOTTED = re.compile(r"\brps3_mj(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
_FROM = re.compile(r"^\s*from (rps3_mj[\w.]*) import ([\w, ]+)$", re.M)


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def test_every_documented_spelling_resolves() -> None:
    """Every ``rps3_mj.x.y`` and ``from rps3_mj.x import a, b`` in the README, models/README.md
    and docs/ names something that exists (``rps3_mj/x.py`` paths too)."""
    seen = 0
    for doc, text in _docs().items():
        for m in _DOTTED.finditer(text):
            dotted = m.group(0)
            if text[m.end() : m.end() + 3] in (".py", ".md"):
                continue  # a file path, checked below
            try:
                _resolve(dotted)
            except (AttributeError, ModuleNotFoundError) as e:
                pytest.fail(f"{doc}: {dotted} does not resolve ({e})")
            # names are documented at their home; an old module is only named as a whole
            old = next((o for o in public.OLD_SPELLINGS if dotted.startswith(o + ".")), None)
            assert old is None, f"{doc}: {dotted} uses the old spelling {old}"
            seen += 1
        for mod, names in _FROM.findall(text):
            for n in names.split(","):
                n = n.split(" as ")[0].strip()
                if n:
                    _resolve(f"{mod}.{n}")
                    assert f"{mod}.{n}" not in public.OLD_SPELLINGS, f"{doc}: {mod}.{n}"
                    assert mod not in public.OLD_SPELLINGS, f"{doc}: from {mod} import"
                    seen += 1
        for path in re.findall(r"`(rps3_mj/[\w/]+\.py)`", text):
            assert (ROOT_DIR / path).exists(), f"{doc}: {path} does not exist"
    assert seen > 30  # the README alone names more than that


def test_tests_and_scripts_use_one_spelling() -> None:
    """tests/ and validate/ import every public name from its home, never an old spelling."""
    home_of: dict[object, str] = {}
    for name in public.MODULES:
        mod = importlib.import_module(name)
        for n in mod.__all__:
            obj = getattr(mod, n)
            if not _is_constant(obj):
                home_of[id(obj)] = name
    bad = []
    for path in sorted([*ROOT_DIR.glob("tests/*.py"), *ROOT_DIR.glob("validate/*.py")]):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rps3_mj")):
                continue
            if node.module in public.OLD_SPELLINGS:
                bad.append(f"{path.name}:{node.lineno} {node.module}")
                continue
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if full in public.OLD_SPELLINGS:
                    bad.append(f"{path.name}:{node.lineno} {full}")
                    continue
                obj = getattr(importlib.import_module(node.module), a.name)
                home = home_of.get(id(obj))
                if (
                    home is not None
                    and home != node.module
                    and not isinstance(obj, types.ModuleType)
                ):
                    bad.append(f"{path.name}:{node.lineno} {full} (home {home})")
    assert bad == []


def test_module_attributes_used_exist() -> None:
    """Every ``alias.name`` on an imported rps3_mj module and every ``from rps3_mj.x import name``
    (also inside functions), in the package, tests/ and validate/, exists: a name dropped from a module (a re-export removed for one home) cannot leave a
    caller behind (statically, including code paths no other test runs)."""
    bad = []
    files = [
        *ROOT_DIR.glob("rps3_mj/**/*.py"),
        *ROOT_DIR.glob("tests/*.py"),
        *ROOT_DIR.glob("validate/*.py"),
    ]
    for path in sorted(files):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases: dict[str, types.ModuleType] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rps3_mj"):
                for a in node.names:
                    try:
                        aliases[a.asname or a.name] = importlib.import_module(
                            f"{node.module}.{a.name}"
                        )
                    except ImportError:  # a name, not a submodule: it must exist (lazy imports too)
                        if not hasattr(importlib.import_module(node.module), a.name):
                            bad.append(
                                f"{path.relative_to(ROOT_DIR)}:{node.lineno} {node.module}.{a.name}"
                            )
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("rps3_mj.") and a.asname:
                        aliases[a.asname] = importlib.import_module(a.name)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and not hasattr(aliases[node.value.id], node.attr)
            ):
                bad.append(
                    f"{path.relative_to(ROOT_DIR)}:{node.lineno} {node.value.id}.{node.attr}"
                )
    assert bad == []
