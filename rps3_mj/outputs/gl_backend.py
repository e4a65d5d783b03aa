"""MuJoCo's OpenGL backend for offscreen rendering: which one, whether it works, its limits.

The backend comes from ``MUJOCO_GL`` as it is when the first context is made: an explicit
value (``egl``, ``osmesa``, ``glfw``/``glx``) is used or fails with :class:`GLBackendError`; with
``MUJOCO_GL`` unset, headless EGL, then OSMesa, then a windowed GLFW context are tried in that
order. A windowed backend can take its process down instead of raising (GLFW without a
display aborts in libc++, SIGABRT), so it is first tried in a short subprocess (:func:`probe`,
cached per process; :func:`start_probe` starts it in the background) and created here only if
it passed; EGL and OSMesa raise when they fail, so they are checked for their library and tried
here directly, with the noise of a half-built context silenced. Every failure is one line:
which backend, what failed, what to install or set.

Importing this module imports neither mujoco nor PyOpenGL and changes no environment
variable; :func:`configure_gl` and :func:`opengl_environment` do, when called.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import gc
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = [
    "DISABLED",
    "HEADLESS_ORDER",
    "WINDOW_BACKENDS",
    "GLBackendError",
    "check_gl_frame_size",
    "configure_gl",
    "create_context",
    "gl_backend",
    "gl_flush_function",
    "max_frame_size",
    "mujoco_gl_problem",
    "opengl_environment",
    "probe",
    "start_probe",
]

#: ``MUJOCO_GL`` values with which MuJoCo loads no OpenGL at all (``mujoco/gl_context.py``).
DISABLED: tuple[str, ...] = ("disable", "disabled", "off", "false", "0")
#: Backends tried, in order, when ``MUJOCO_GL`` is unset.
HEADLESS_ORDER: tuple[str, ...] = ("egl", "osmesa", "glfw")
#: Seconds a probe may take (an import of mujoco and a 16 x 16 context: ~0.5 s quiet, ~3 s on
#: 2 loaded cores); a backend that hangs longer counts as not working.
PROBE_TIMEOUT_S = 60.0

# what MuJoCo accepts (mujoco/rendering/classic/gl_context.py, per platform)
_ENABLED = ("enable", "enabled", "on", "true", "1", "glfw", "")
_PLATFORM_GL = {"linux": ("glx", "egl", "osmesa"), "win32": ("wgl",), "darwin": ("cgl",)}
_APT_EGL = "apt-get install libegl1 libgl1-mesa-dri"
_APT_OSMESA = "apt-get install libosmesa6"


class GLBackendError(RuntimeError):
    """No OpenGL context could be created for offscreen rendering.

    Attributes:
        attempts: ``(backend, error message)`` of every backend tried.
    """

    def __init__(self, message: str, *, attempts: Sequence[tuple[str, str]] = ()) -> None:
        super().__init__(message)
        self.attempts = tuple(attempts)


def _valid_values() -> tuple[str, ...]:
    plat = "linux" if sys.platform.startswith("linux") else sys.platform
    return _ENABLED + _PLATFORM_GL.get(plat, ()) + DISABLED


def mujoco_gl_problem(value: str | None, *, renders: bool = True) -> str | None:
    """What is wrong with ``MUJOCO_GL=value`` (one line, with the fix), or None.

    Args:
        value: the variable's value (None: unset).
        renders: the caller will render; then a value that disables OpenGL is a problem too.
    """
    if value is None:
        return None
    v = value.strip().lower()
    if v not in _valid_values():
        known = ", ".join(b for b in ("egl", "osmesa", "glfw") if b in _valid_values())
        return (
            f"MUJOCO_GL={value!r} is not an OpenGL backend MuJoCo knows (use {known}, or unset "
            "it: then EGL, OSMesa and GLFW are tried in turn)"
        )
    if renders and v in DISABLED:
        return (
            f"MUJOCO_GL={value!r} turns MuJoCo's OpenGL off and this command renders: unset "
            "it or set MUJOCO_GL=egl (headless)"
        )
    return None


def _name(value: str) -> str:
    """The backend a ``MUJOCO_GL`` value selects (``egl``, ``osmesa``, ``glfw``...)."""
    v = value.strip().lower()
    return "glfw" if v in _ENABLED or v == "glx" else v


def _requested() -> tuple[str, ...]:
    """The backends to try now: the one ``MUJOCO_GL`` names, or :data:`HEADLESS_ORDER`."""
    value = os.environ.get("MUJOCO_GL")
    if value is None or not value.strip():
        return HEADLESS_ORDER
    problem = mujoco_gl_problem(value)
    if problem is not None:
        raise GLBackendError(problem, attempts=[(value, problem)])
    return (_name(value),)


def configure_gl(backend: str | None = None) -> str:
    """Choose MuJoCo's OpenGL backend by setting ``MUJOCO_GL``, if that is still possible.

    An explicit ``MUJOCO_GL`` in the environment is never overridden, and nothing is set once
    mujoco is imported (it reads ``MUJOCO_GL`` at its import).

    Args:
        backend: ``"egl"``, ``"osmesa"`` or ``"glfw"``; ``None`` picks ``egl`` if libEGL can be
            found, else ``osmesa`` if libOSMesa can be found, else ``egl`` (which then fails with
            a :class:`GLBackendError` naming what to install).

    Returns:
        The backend in effect (the value of ``MUJOCO_GL``; ``""`` if mujoco was already imported
        without it).
    """
    current = os.environ.get("MUJOCO_GL", "")
    if current or "mujoco" in sys.modules:
        return current.lower()
    if backend is None:
        backend = "egl"
        if ctypes.util.find_library("EGL") is None and ctypes.util.find_library("OSMesa"):
            backend = "osmesa"
    os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


@contextlib.contextmanager
def opengl_environment(renders: bool, *, probe: bool = True) -> Iterator[None]:
    """The OpenGL setting of one command, made before anything imports mujoco.

    A command that renders (``renders=True``) gets ``MUJOCO_GL`` checked
    (:func:`mujoco_gl_problem`: :class:`GLBackendError` if it is not a backend) and, with
    ``probe``, the backend's probe started in the background (:func:`start_probe`). A command that renders nothing runs with
    ``MUJOCO_GL=disable`` (also in its child processes), so that it never needs OpenGL, whatever
    the user's value; the user's value is restored afterwards. Once mujoco is imported nothing
    can change and nothing is done.
    """
    if "mujoco" in sys.modules:
        yield
        return
    value = os.environ.get("MUJOCO_GL")
    if renders:
        problem = mujoco_gl_problem(value)
        if problem is not None:
            raise GLBackendError(problem, attempts=[(value or "", problem)])
        if probe:
            start_probe()
        yield
        return
    os.environ["MUJOCO_GL"] = "disable"
    try:
        yield
    finally:
        if value is None:
            os.environ.pop("MUJOCO_GL", None)
        else:
            os.environ["MUJOCO_GL"] = value


def gl_backend() -> str:
    """The OpenGL backend MuJoCo loaded in this process (``"egl"``, ``"osmesa"``, ``"glfw"``...)."""
    try:
        from mujoco.rendering.classic import gl_context

        return str(getattr(gl_context, "_MUJOCO_GL", "")) or "glfw"
    except ImportError:  # pragma: no cover - older mujoco layouts
        return os.environ.get("MUJOCO_GL", "") or "glfw"


# ----------------------------------------------------------------------------------------------
# the probe: a backend tried in a subprocess first

_PROBE_SCRIPT = r"""
import json
import mujoco
ctx = mujoco.GLContext(16, 16)
ctx.make_current()
m = mujoco.MjModel.from_xml_string("<mujoco/>")
con = mujoco.MjrContext(m, int(mujoco.mjtFontScale.mjFONTSCALE_100))
size = [1 << 30, 1 << 30]
try:
    from OpenGL import GL
    import numpy as np
    rb = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
    vp = [int(v) for v in np.ravel(GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS))]
    size = [min(rb, vp[0]), min(rb, vp[1])]
except Exception:
    pass
con.free()
ctx.free()
print("RPS3-GL-PROBE " + json.dumps(size))
"""

#: per backend: ``(problem or None, (max width, max height))``, once per process
_PROBED: dict[str, tuple[str | None, tuple[int, int]]] = {}
_RUNNING: dict[str, subprocess.Popen[str]] = {}


def _probe_env(backend: str) -> dict[str, str]:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco.egl / mujoco.osmesa set it for their platform
    return env


def start_probe(backends: Sequence[str] | None = None) -> None:
    """Start the probe of the first backend to try (:func:`probe`) in the background, so that
    it overlaps the caller's own start-up; a no-op when it has run or is running."""
    try:
        first = (backends or _requested())[0]
    except GLBackendError:
        return  # reported by the first context
    if backends is None and first not in WINDOW_BACKENDS:
        return  # tried in this process (see WINDOW_BACKENDS)
    if first in _PROBED or first in _RUNNING:
        return
    _RUNNING[first] = subprocess.Popen(
        [sys.executable, "-c", _PROBE_SCRIPT],
        env=_probe_env(first),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _verdict(backend: str, code: int, out: str, err: str) -> tuple[str | None, tuple[int, int]]:
    for line in out.splitlines():
        if line.startswith("RPS3-GL-PROBE ") and code == 0:
            w, h = json.loads(line.split(" ", 1)[1])
            return None, (int(w), int(h))
    if code < 0:
        try:
            why = f"the process was killed by {signal.Signals(-code).name}"
        except ValueError:
            why = f"the process was killed by signal {-code}"
    else:
        lines = [ln.strip() for ln in err.splitlines() if ln.strip()]
        why = (lines[-1] if lines else f"exit status {code}")[:200]
    return f"{why}; {_hint(backend)}", (0, 0)


def probe(backend: str) -> str | None:
    """Whether ``backend`` can make an OpenGL context, tried in a subprocess (a backend that
    aborts takes only that process down): None if it can, else one line saying what failed
    and what to install or set. Cached per process."""
    if backend not in _PROBED:
        proc = _RUNNING.pop(backend, None)
        if proc is None:
            start_probe([backend])
            proc = _RUNNING.pop(backend)
        try:
            out, err = proc.communicate(timeout=PROBE_TIMEOUT_S)
            _PROBED[backend] = _verdict(backend, proc.returncode, out, err)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            why = f"no answer within {PROBE_TIMEOUT_S:g} s; {_hint(backend)}"
            _PROBED[backend] = (why, (0, 0))
        except BaseException:  # an interrupt: do not leave the probe running
            proc.kill()
            proc.communicate()
            raise
    return _PROBED[backend][0]


def _hint(backend: str) -> str:
    """What to install or set when ``backend`` does not work here."""
    if backend == "egl":
        return f"install EGL with Mesa ({_APT_EGL}) or set MUJOCO_GL=osmesa ({_APT_OSMESA})"
    if backend == "osmesa":
        return f"install OSMesa ({_APT_OSMESA}) or set MUJOCO_GL=egl ({_APT_EGL})"
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return f"{backend} needs a display and DISPLAY is not set: set MUJOCO_GL=egl (headless)"
    return f"check the display or set MUJOCO_GL=egl (headless, {_APT_EGL})"


#: Backends that can take their process down instead of raising (GLFW without a display
#: aborts in libc++): tried in a subprocess first (:func:`probe`). EGL and OSMesa fail with
#: Python exceptions and are tried here directly (a subprocess costs an import of mujoco,
#: ~2 s on 2 loaded cores, and would triple a short render's setup).
WINDOW_BACKENDS: tuple[str, ...] = ("glfw",)
_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}
#: the backend this process renders with and its frame limit (width, height), once chosen
_CHOSEN: dict[str, tuple[str, tuple[int, int]]] = {}


class _Unusable(Exception):
    """A backend that does not work here (its message says what failed and the fix)."""


def _query_frame_size() -> tuple[int, int]:
    """(width, height) limit of the current OpenGL context (see :func:`max_frame_size`)."""
    try:
        import numpy as np
        from OpenGL import GL

        rb = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
        vp = [int(v) for v in np.ravel(GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS))]
        return (min(rb, vp[0]), min(rb, vp[1]))
    except Exception:  # noqa: BLE001 - no query possible: do not limit here
        return (1 << 30, 1 << 30)


def _current_context(name: str, width: int, height: int) -> Any:
    """A current OpenGL context of backend ``name``; :class:`_Unusable` if it cannot be made.

    A context whose constructor failed half-way is freed here with Python's "Exception
    ignored in __del__" report silenced (osmesa without libOSMesa printed a traceback)."""
    if name in WINDOW_BACKENDS:
        problem = probe(name)
        if problem is not None:
            raise _Unusable(problem)
    lib = _LIBRARIES.get(name)
    if lib is not None and ctypes.util.find_library(lib) is None:
        raise _Unusable(f"lib{lib} is not installed; {_hint(name)}")
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        try:
            ctx = _context_factory(name)(width, height)
            ctx.make_current()
            return ctx
        except Exception as err:  # noqa: BLE001 - any failure means "this backend does not work"
            msg = f"{type(err).__name__}: {err}".strip()[:200]
        gc.collect()  # the half-built context goes now, while its __del__ is silenced
    finally:
        sys.unraisablehook = hook
    raise _Unusable(f"{msg}; {_hint(name)}")


def _failure(failed: list[tuple[str, str]], explicit: bool) -> GLBackendError:
    if explicit:
        return GLBackendError(
            f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}: cannot create an OpenGL context "
            f"({failed[0][1]})",
            attempts=failed,
        )
    tried = "; ".join(f"{n}: {p.split(';')[0]}" for n, p in failed)
    return GLBackendError(
        f"no OpenGL backend works here ({tried}); install EGL with Mesa ({_APT_EGL}) and run "
        f"with MUJOCO_GL=egl, or OSMesa ({_APT_OSMESA}) with MUJOCO_GL=osmesa",
        attempts=failed,
    )


def _context(width: int, height: int) -> tuple[Any, str]:
    """A current context of ``width`` x ``height`` on the chosen backend; the first call of a
    process chooses it (the first of :func:`_requested` that works) and measures its limit."""
    if _CHOSEN:
        name, limit = _CHOSEN[""]
        check_gl_frame_size(width, height, limit)
        try:
            return _current_context(name, width, height), name
        except _Unusable as err:
            raise _failure([(name, str(err))], explicit=True) from None
    names = _requested()
    failed = []
    for name in names:
        try:
            ctx = _current_context(name, width, height)
        except _Unusable as err:
            failed.append((name, str(err)))
            continue
        limit = _PROBED[name][1] if name in _PROBED else _query_frame_size()
        _CHOSEN[""] = (name, limit)
        try:
            check_gl_frame_size(width, height, limit)
        except ValueError:
            ctx.free()
            raise
        return ctx, name
    raise _failure(failed, explicit=len(names) == 1 and bool(os.environ.get("MUJOCO_GL")))


def max_frame_size() -> tuple[int, int]:
    """The largest offscreen frame (width, height) in pixels the OpenGL backend can allocate
    (``GL_MAX_RENDERBUFFER_SIZE`` limited by ``GL_MAX_VIEWPORT_DIMS``; 16384 x 16384 on Mesa
    llvmpipe); the first call may make a 16 x 16 context to choose the backend.

    Raises:
        GLBackendError: no OpenGL context can be created (the message says what to install).
    """
    if not _CHOSEN:
        ctx, _ = _context(16, 16)
        ctx.free()
    return _CHOSEN[""][1]


# ----------------------------------------------------------------------------------------------
# contexts in this process


def _pyopengl_free_for(platform: str) -> bool:
    """PyOpenGL can still bind to ``platform`` (it binds once, at its first import)."""
    bound = os.environ.get("PYOPENGL_PLATFORM", "")
    return not ("OpenGL" in sys.modules and bound.lower() != platform)


def _context_factory(backend: str) -> Callable[[int, int], Any]:
    """The GLContext class of ``backend`` (imported now; PyOpenGL must be free to bind)."""
    if backend in ("egl", "osmesa"):
        if not _pyopengl_free_for(backend):
            raise ImportError(
                f"PyOpenGL is already bound to {os.environ.get('PYOPENGL_PLATFORM')!r}"
            )
        if backend == "egl":
            from mujoco.egl import GLContext as EGLContext  # sets PYOPENGL_PLATFORM if unset

            return EGLContext
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"
        from mujoco.osmesa import GLContext as OSMesaContext

        return OSMesaContext
    from mujoco.glfw import GLContext as GLFWContext

    return GLFWContext


def check_gl_frame_size(width: int, height: int, limit: tuple[int, int] | None = None) -> None:
    """Raise ``ValueError`` if a frame exceeds ``limit`` (default :func:`max_frame_size`)."""
    limit = max_frame_size() if limit is None else limit
    if width > limit[0] or height > limit[1]:
        raise ValueError(
            f"size {width}x{height} exceeds the offscreen buffer this OpenGL can "
            f"allocate (at most {limit[0]}x{limit[1]} pixels)"
        )


def create_context(width: int, height: int, model: Any, font_scale: int) -> tuple[Any, Any, str]:
    """A current OpenGL context of ``width`` x ``height`` pixels and an ``MjrContext`` for
    ``model`` rendering offscreen, on this process's backend (see the module doc).

    Returns:
        ``(GL context, MjrContext, backend name)``; free both when done.

    Raises:
        ValueError: the frame exceeds :func:`max_frame_size`.
        GLBackendError: no backend works (one line: which failed, what to install or set).
    """
    import mujoco

    ctx, name = _context(width, height)
    try:
        con = mujoco.MjrContext(model, font_scale)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
    except Exception as err:
        with contextlib.suppress(Exception):
            ctx.free()
        msg = f"{type(err).__name__}: {err}".strip()
        raise GLBackendError(
            f"OpenGL backend {name}: MuJoCo cannot render with its context ({msg}); {_hint(name)}",
            attempts=[(name, msg)],
        ) from err
    return ctx, con, name


def gl_flush_function() -> Callable[[], None] | None:
    """``glFlush`` of the current context (PyOpenGL), or None if it cannot be bound: then a
    frame's rasterization starts at ``mjr_readPixels`` instead (same pixels, less overlap)."""
    try:
        from OpenGL import GL

        gl_flush, gl_error = GL.glFlush, GL.GLError
        with contextlib.suppress(gl_error):
            gl_flush()
    except Exception:  # noqa: BLE001 - no PyOpenGL for this platform: nothing to overlap
        return None

    def flush() -> None:
        # PyOpenGL reports an error flag an earlier call left; flushed anyway
        with contextlib.suppress(gl_error):
            gl_flush()

    return flush
