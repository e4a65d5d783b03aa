"""Sphinx configuration of the rps3_mj API reference (built by .ci/run, see README "Reference").

Build offline::

    pip install -e ".[docs]"
    python -m sphinx -W --keep-going -n -b html docs/reference build/docs

Choices:
- Sphinx + autodoc: the ecosystem this package lives in (MuJoCo, Pinocchio, dm_control, numpy)
  documents its Python APIs with it, it reads the docstrings we already have, and it builds
  offline with nothing but the ``docs`` extra (no network, no hosted service). mkdocs +
  mkdocstrings would need a Markdown toolchain and plugins the project does not otherwise use.
- napoleon, not numpydoc: the docstrings follow MuJoCo's rollout.py (Google style: ``Args:``,
  ``Returns:``, ``Raises:``, ``Attributes:``); napoleon reads that style and ships with Sphinx,
  numpydoc reads only the numpy style (every docstring would have to be rewritten).
- alabaster, Sphinx's bundled theme: no extra dependency.
- ``-W -n``: a warning fails the build and every cross-reference must resolve (nitpicky).
  Only references to other projects' types are ignored (below): without network access there
  is no intersphinx inventory to resolve ``numpy.ndarray`` or ``mujoco.MjModel`` against.
"""

from __future__ import annotations

import importlib.metadata
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # document this checkout, not an installed copy

from rps3_mj.public import ROOT as ROOT_NAMES  # noqa: E402 (after the path is set)

project = "rps3_mj"
author = "rps3_mj contributors"
try:
    release = importlib.metadata.version("rps3_mj")
except importlib.metadata.PackageNotFoundError:  # a bare checkout
    release = "unknown"
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
exclude_patterns: list[str] = []
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = "rps3_mj reference"

autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_attr_annotations = False  # Attributes: sections say shape and unit in words

nitpicky = True
#: Other projects' packages and type names: offline there is no intersphinx inventory to resolve
#: them against (``re.fullmatch``). Our own names are never listed: a broken one fails the build.
_EXTERNAL_PACKAGES = [
    "numpy",
    "np",
    "npt",
    "mujoco",
    "matplotlib",
    "numba",
    "scipy",
    "dask",
    "distributed",
    "imageio",
    "trimesh",
    "argparse",
    "collections",
    "concurrent",
    "typing",
    "typing_extensions",
    "enum",
    "pathlib",
    "os",
    "io",
    "tomllib",
    "threading",
    "queue",
    "multiprocessing",
    "dataclasses",
    "types",
    "subprocess",
    "json",
    "signal",
]
_EXTERNAL_NAMES = [
    "tomllib",
    "NDArray",
    "ArrayLike",
    "DTypeLike",
    "Path",
    "TextIO",
    "IO",
    "Any",
    "Callable",
    "Iterable",
    "Iterator",
    "Sequence",
    "Mapping",
    "MutableMapping",
    "Generator",
    "Literal",
    "Self",
    "TypeAlias",
    "Protocol",
    "Enum",
    "ModuleType",
    "Figure",
    "Axes",
    "MjModel",
    "MjData",
    "MjSpec",
    "ndarray",
    "float64",
    "int64",
    "bool_",
    "Future",
    "Executor",
    "Client",
    "Namespace",
    "ArgumentParser",
    "Event",
    "Thread",
    "Lock",
    "Condition",
    "Queue",
    "Popen",
    "Renderer",
    "dtype",
    "generic",
    "floating",
    "integer",
]
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(_EXTERNAL_PACKAGES)})\..*"),
    (r"py:.*", f"({'|'.join(_EXTERNAL_NAMES)})"),
    # a private parameter's type in a signature (``_frames: _Frames``): private, not documented
    (r"py:class", r"(.*\.)?_[A-Za-z]\w*"),
]


def _resolve_short_names(app, env, node, contnode):
    """Resolve an unqualified Python reference (``Params``, ``:func:`load```) or one relative to
    the current module when exactly one documented object has that name. A fully qualified
    target that does not exist (an old or a private spelling) still fails the build."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    modname = node.get("py:module") or ""
    qualified = target.startswith("rps3_mj.") and not target.startswith(modname + ".")
    if qualified:
        return None
    domain = env.get_domain("py")
    suffix = "." + target
    found = [name for name in domain.objects if name.endswith(suffix)]
    if target in ROOT_NAMES:
        found = [f"rps3_mj.{target}"]
    if len(found) != 1:
        return None
    obj = domain.objects[found[0]]
    from sphinx.util.nodes import make_refnode

    return make_refnode(app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, found[0])


def _canonical_root_names(app, env, node, contnode):
    """``rps3_mj.model.params.Params`` (from a type hint) is documented as ``rps3_mj.Params``."""
    target = node.get("reftarget", "")
    short = target.rsplit(".", 1)[-1]
    if node.get("refdomain") == "py" and short in ROOT_NAMES and target.startswith("rps3_mj."):
        node["reftarget"] = f"rps3_mj.{short}"
        domain = env.get_domain("py")
        obj = domain.objects.get(f"rps3_mj.{short}")
        if obj is not None:
            from sphinx.util.nodes import make_refnode

            return make_refnode(
                app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, f"rps3_mj.{short}"
            )
    return _resolve_short_names(app, env, node, contnode)


_DATA_DOCSTRINGS: dict[str, list[str]] = {}


def _keep_data_docstring(app, what, name, obj, options, lines):
    """Napoleon reads the first line of a data/attribute docstring as ``type: description``;
    ours are prose (``#: Length (m) of the cylinder mesh: ...``). Keep the text as written:
    saved before napoleon (priority 400 < its 500), restored after it (600)."""
    if what in ("data", "attribute", "property"):
        _DATA_DOCSTRINGS[name] = list(lines)


def _restore_data_docstring(app, what, name, obj, options, lines):
    if what in ("data", "attribute", "property") and name in _DATA_DOCSTRINGS:
        lines[:] = _DATA_DOCSTRINGS.pop(name)


def _skip_tuple_fields(app, what, name, obj, skip, options):
    """A NamedTuple's fields are documented by its ``Attributes:`` section, not again as
    members ("Alias for field number 0")."""
    if (getattr(obj, "__doc__", None) or "").startswith("Alias for field number"):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_tuple_fields)
    app.connect("missing-reference", _canonical_root_names)
    app.connect("autodoc-process-docstring", _keep_data_docstring, priority=400)
    app.connect("autodoc-process-docstring", _restore_data_docstring, priority=600)
