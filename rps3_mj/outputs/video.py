"""Offscreen MuJoCo videos (H.264 mp4) of rps3 simulations.

What a frame shows: the real platform (pose ``q``), a translucent "ghost" of the reference pose
``q_ref`` (the mocap body ``ghost`` of ``models/scene.xml``, which does not change the dynamics),
the legs coloured by their actuator force on a diverging colormap (blue = pulling, grey = 0,
red = pushing; symmetric range ``[-F_max, F_max]`` shared by all panels), and an overlay with the
time (s), controller, scenario, leg forces (N) and the current tracking error ``e = x - x_ref`` of
the independent coordinates ``x = (phi, theta, Zc)`` in mrad, mrad, mm with 3 significant figures
(the units of the ``rps3 simulate`` table). Two or more simulations render side by side as
panels of one video (e.g. SMC and FL of the same scenario).

How: each frame's pose is interpolated from the samples at the frame's simulation time, projected
onto the constraint manifold with :func:`rps3_mj.model.kinematics.full_pose`, written with
:func:`rps3_mj.mj.state.set_state` (kinematics only, no stepping), rendered offscreen by MuJoCo's
OpenGL renderer into one shared framebuffer (one viewport per panel, one ``glReadPixels``), and
streamed to ffmpeg (``imageio-ffmpeg``) frame by frame: no list of frames is held in memory.
Playback is real time by default: video second = simulation second x ``slowmo``.

Speed on a CPU-only machine (Mesa llvmpipe): shadows, reflections, skybox, haze and
multisampling (``model.vis.quality.offsamples = 0``) are switched off on the renderer's private
copy of the model; ``validate/bench_render.py`` measures the ms per frame.

OpenGL backend, chosen at the first render (importing this module changes nothing): an
explicit ``MUJOCO_GL`` (set before ``mujoco`` is imported) is used as MuJoCo loaded it; otherwise
headless EGL, then OSMesa, then MuJoCo's default windowed GLFW context are tried in that order
(see ``_gl_candidates``). :func:`configure_gl` still sets ``MUJOCO_GL`` for callers that want
to fix the backend before importing mujoco.
If no context can be created, :class:`GLBackendError` says what to install.

Conventions (README, "Conventions"): SI units, radians, base frame XYZ (Z up, X toward P1), pose
``q = [Xc, Yc, Zc, phi, theta, psi]`` with ``T = Rx(phi) Ry(theta) Rz(psi)``, quaternions
``[w, x, y, z]``. This module never prints; progress is reported through a callback.
"""

from __future__ import annotations

import copy
import ctypes.util
import functools
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from time import perf_counter
from typing import TYPE_CHECKING, Any

__all__ = [
    "DEFAULT_CAMERA",
    "DEFAULT_FPS",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_SIZE",
    "GHOST_BODY",
    "GHOST_INFLATE",
    "VIDEO_SUFFIXES",
    "Episode",
    "FrameEncoder",
    "FrameRenderer",
    "GLBackendError",
    "Quality",
    "RenderStats",
    "add_render_arguments",
    "check_video_request",
    "configure_gl",
    "drop_unused_gl_resources",
    "force_colors",
    "frame_times",
    "ghost_scale",
    "gl_backend",
    "max_frame_size",
    "overlay_texts",
    "parse_size",
    "render_from_args",
    "render_options_from_args",
    "render_result",
    "render_video",
    "size_arg",
]

if TYPE_CHECKING:  # pragma: no cover
    import argparse


class Quality(StrEnum):
    """Render quality.

    ``FAST`` (default): no shadows, reflections, skybox, haze, fog, textures or multisampling;
    textured materials (the checker floor) get their texture's mean colour. On Mesa llvmpipe the
    floor texture alone triples the cost of a 1280x720 frame. ``FULL``: the scene as authored
    (shadows, reflections, textures, skybox, the model's multisampling).
    """

    FAST = "fast"
    FULL = "full"


class GLBackendError(RuntimeError):
    """No OpenGL context could be created for offscreen rendering.

    Attributes:
        attempts: ``(backend, error message)`` of every backend tried.
    """

    def __init__(self, message: str, *, attempts: Sequence[tuple[str, str]] = ()) -> None:
        super().__init__(message)
        self.attempts = tuple(attempts)


_INSTALL_HINT = (
    "Install an OpenGL backend: EGL with Mesa's software driver (Debian/Ubuntu: "
    "`apt-get install libegl1 libgl1-mesa-dri`), then run with MUJOCO_GL=egl; or OSMesa "
    "(`apt-get install libosmesa6`), then run with MUJOCO_GL=osmesa. MUJOCO_GL must be set "
    "before mujoco is imported."
)


def configure_gl(backend: str | None = None) -> str:
    """Choose MuJoCo's OpenGL backend by setting ``MUJOCO_GL``, if that is still possible.

    MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is first imported, so this only has an effect
    before that import. An explicit ``MUJOCO_GL`` in the environment is never overridden.

    Args:
        backend: ``"egl"``, ``"osmesa"`` or ``"glfw"``; ``None`` picks ``egl`` if libEGL can be
            found, else ``osmesa`` if libOSMesa can be found, else ``egl`` (which then fails with
            a :class:`GLBackendError` naming what to install).

    Returns:
        The backend in effect (the value of ``MUJOCO_GL``; ``""`` if mujoco was already imported
        without it, i.e. MuJoCo's default, a windowed GLFW context).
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


try:
    import mujoco
except (ImportError, AttributeError, OSError) as _err:  # e.g. MUJOCO_GL=osmesa, no libOSMesa
    raise GLBackendError(
        f"importing mujoco failed with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} "
        f"({type(_err).__name__}: {_err}). " + _INSTALL_HINT,
        attempts=[(os.environ.get("MUJOCO_GL", ""), str(_err))],
    ) from _err
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from rps3_mj.files import atomic_path  # noqa: E402
from rps3_mj.mj.builder import quat_from_matrix  # noqa: E402
from rps3_mj.mj.index import ModelIndex  # noqa: E402
from rps3_mj.mj.loader import load, params_from_model  # noqa: E402
from rps3_mj.mj.state import set_state  # noqa: E402
from rps3_mj.model import kinematics as kin  # noqa: E402
from rps3_mj.model.params import Params  # noqa: E402

#: Default video size (width, height) in pixels (whole video; panels share the width).
DEFAULT_SIZE: tuple[int, int] = (1280, 720)
#: Default frame rate of the video (frames per video second).
DEFAULT_FPS: float = 30.0
#: Default camera (one of the cameras of ``models/scene.xml``: ``iso``, ``side``, ``track``).
DEFAULT_CAMERA: str = "iso"
#: Default limit on the number of frames of one video (``--max-frames``): 100 000 frames are
#: 55 min of video at 30 fps and about an hour of rendering on 2 CPU cores.
DEFAULT_MAX_FRAMES: int = 100_000
#: File suffixes of containers that hold H.264 (what ``--out`` of a video may end in).
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".m4v", ".mov", ".mkv")
#: Name of the mocap body that shows the reference pose.
GHOST_BODY: str = "ghost"
#: Geoms recoloured by the leg force, per leg (names from :mod:`rps3_mj.mjmodel`).
LEG_GEOMS: tuple[tuple[str, ...], ...] = tuple(
    (f"leg{k}_cylinder", f"leg{k}_rod") for k in (1, 2, 3)
)

#: Scale factors (in-plane, in-plane, normal) of the drawn ghost plate: 3% wider and 60% thicker
#: than the platform plate (2 cm), so that at zero tracking error the ghost encloses the platform
#: instead of sharing its faces (z-fighting stripes). Applied in each ghost geom's own frame
#: along the axis where the plate is thinnest (its normal: MuJoCo re-orients a mesh to its
#: principal axes, which puts the plate normal on the mesh's local x), see :func:`ghost_scale`.
GHOST_INFLATE: NDArray[np.float64] = np.array([1.03, 1.03, 1.6])

# Diverging "coolwarm" colormap (Moreland 2009), anchors at -1, -0.5, 0, 0.5, 1 of F / F_max.
_CMAP_X = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
_CMAP_RGB = np.array(
    [
        [0.230, 0.299, 0.754],
        [0.552, 0.690, 0.996],
        [0.865, 0.865, 0.865],
        [0.958, 0.604, 0.483],
        [0.706, 0.016, 0.150],
    ]
)


def gl_backend() -> str:
    """The OpenGL backend MuJoCo loaded in this process (``"egl"``, ``"osmesa"``, ``"glfw"``...)."""
    try:
        from mujoco.rendering.classic import gl_context

        return str(getattr(gl_context, "_MUJOCO_GL", "")) or "glfw"
    except ImportError:  # pragma: no cover - older mujoco layouts
        return os.environ.get("MUJOCO_GL", "") or "glfw"


def _pyopengl_free_for(platform: str) -> bool:
    """PyOpenGL can still bind to ``platform`` (it binds once, at its first import)."""
    bound = os.environ.get("PYOPENGL_PLATFORM", "")
    return not ("OpenGL" in sys.modules and bound.lower() != platform)


def _egl_context(width: int, height: int) -> Any:
    if not _pyopengl_free_for("egl"):
        raise ImportError(f"PyOpenGL is already bound to {os.environ.get('PYOPENGL_PLATFORM')!r}")
    from mujoco.egl import GLContext as EGLContext  # sets PYOPENGL_PLATFORM=egl if unset

    return EGLContext(width, height)


def _osmesa_context(width: int, height: int) -> Any:
    if not _pyopengl_free_for("osmesa"):
        raise ImportError(f"PyOpenGL is already bound to {os.environ.get('PYOPENGL_PLATFORM')!r}")
    os.environ["PYOPENGL_PLATFORM"] = "osmesa"
    from mujoco.osmesa import GLContext as OSMesaContext

    return OSMesaContext(width, height)


def _gl_candidates() -> list[tuple[str, Callable[[int, int], Any]]]:
    """The OpenGL context factories to try, in order: MuJoCo's loaded backend first when
    ``MUJOCO_GL`` chose it, then headless EGL and OSMesa, then (when nothing was chosen)
    MuJoCo's default windowed GLFW context."""
    loaded = gl_backend()
    chosen = bool(os.environ.get("MUJOCO_GL"))
    out: list[tuple[str, Callable[[int, int], Any]]] = []
    if chosen:
        out.append((loaded, mujoco.GLContext))
    for name, make in (("egl", _egl_context), ("osmesa", _osmesa_context)):
        if not (chosen and name == loaded):
            out.append((name, make))
    if not chosen:
        out.append((loaded, mujoco.GLContext))
    return out


_MAX_FRAME_SIZE: list[tuple[int, int]] = []


def max_frame_size() -> tuple[int, int]:
    """The largest offscreen frame (width, height) in pixels the OpenGL backend can allocate
    (``GL_MAX_RENDERBUFFER_SIZE`` limited by ``GL_MAX_VIEWPORT_DIMS``; 16384 x 16384 on Mesa
    llvmpipe). Queried once per process with a 16 x 16 context.

    Raises:
        GLBackendError: no OpenGL context can be created (the message says what to install).
    """
    if _MAX_FRAME_SIZE:
        return _MAX_FRAME_SIZE[0]
    m = mujoco.MjModel.from_xml_string("<mujoco/>")
    ctx, con, _ = _create_gl(16, 16, m, int(mujoco.mjtFontScale.mjFONTSCALE_100), check_size=False)
    try:
        size = _query_frame_size()
    finally:
        con.free()
        ctx.free()
    _MAX_FRAME_SIZE.append(size)
    return size


def _query_frame_size() -> tuple[int, int]:
    """(width, height) limit of the current OpenGL context (see :func:`max_frame_size`)."""
    try:
        from OpenGL import GL

        rb = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
        vp = [int(v) for v in np.ravel(GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS))]
        return (min(rb, vp[0]), min(rb, vp[1]))
    except Exception:  # noqa: BLE001 - no query possible: do not limit here
        return (1 << 30, 1 << 30)


def _check_frame_size(width: int, height: int) -> None:
    limit = _MAX_FRAME_SIZE[0]
    if width > limit[0] or height > limit[1]:
        raise ValueError(
            f"size {width}x{height} exceeds the offscreen buffer this OpenGL can "
            f"allocate (at most {limit[0]}x{limit[1]} pixels)"
        )


def _create_gl(
    width: int, height: int, model: mujoco.MjModel, font_scale: int, *, check_size: bool = True
) -> tuple[Any, Any, str]:
    """A current OpenGL context and an ``MjrContext`` for ``model``: the backend MuJoCo loaded
    in the order of ``_gl_candidates``; :class:`GLBackendError` otherwise."""
    attempts: list[tuple[str, str]] = []

    def attempt(name: str, make: Callable[[], Any]) -> tuple[Any, Any, str] | None:
        ctx = None

        def failed(err: Exception) -> None:
            attempts.append((name, f"{type(err).__name__}: {err}".strip()))
            if ctx is not None:
                try:
                    ctx.free()
                except Exception:  # noqa: BLE001, S110 - best effort: the error that matters is recorded
                    pass

        try:
            ctx = make()
            ctx.make_current()
        except Exception as err:  # noqa: BLE001 - any failure means "this backend does not work"
            failed(err)
            return None
        if check_size:  # a working context: a frame it cannot hold is the size's fault
            if not _MAX_FRAME_SIZE:
                _MAX_FRAME_SIZE.append(_query_frame_size())
            try:
                _check_frame_size(width, height)
            except ValueError:
                ctx.free()
                raise
        try:
            con = mujoco.MjrContext(model, font_scale)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
            return ctx, con, name
        except Exception as err:  # noqa: BLE001 - any failure means "this backend does not work"
            failed(err)
            return None

    if check_size and _MAX_FRAME_SIZE:
        _check_frame_size(width, height)
    for name, make in _gl_candidates():
        got = attempt(name, functools.partial(make, width, height))
        if got is not None:
            return got
    tried = "; ".join(f"{name}: {msg}" for name, msg in attempts)
    raise GLBackendError(
        f"cannot create an OpenGL context for offscreen rendering ({tried}). " + _INSTALL_HINT,
        attempts=attempts,
    )


# ----------------------------------------------------------------------------------------------
# inputs


def _float_array(a: ArrayLike, shape: tuple[int | None, ...], name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, arr.shape, strict=True)
    ):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


@dataclass(frozen=True)
class Episode:
    """One simulation to render, as plain arrays (the core input of this module).

    Attributes:
        t: (n,) sample times (s), strictly increasing.
        q: (n, 6) platform pose [Xc, Yc, Zc (m), phi, theta, psi (rad)] in the base frame.
        q_ref: (n, 6) reference pose, same layout (shown as the ghost).
        F: (n, 3) leg forces (N), > 0 extends the leg.
        error: (n, 3) tracking error ``x - x_ref`` of ``x = (phi, theta, Zc)`` (rad, rad, m);
            default computed from ``q`` and ``q_ref``.
        controller: label shown in the overlay (e.g. ``"SMC"``).
        scenario: label shown in the overlay.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    q_ref: NDArray[np.float64]
    F: NDArray[np.float64]
    error: NDArray[np.float64] | None = None
    controller: str = ""
    scenario: str = ""

    def __post_init__(self) -> None:
        t = _float_array(self.t, (None,), "t")
        n = t.shape[0]
        if n < 1:
            raise ValueError("t must hold at least one sample, got 0")
        if n > 1 and not np.all(np.diff(t) > 0):
            raise ValueError("t must be strictly increasing")
        q = _float_array(self.q, (n, 6), "q")
        q_ref = _float_array(self.q_ref, (n, 6), "q_ref")
        F = _float_array(self.F, (n, 3), "F")
        if self.error is None:
            idx = list(kin.X_INDEX)
            error = q[:, idx] - q_ref[:, idx]
        else:
            error = _float_array(self.error, (n, 3), "error")
        for name, arr in (("t", t), ("q", q), ("q_ref", q_ref)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "q_ref", q_ref)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "error", error)
        object.__setattr__(self, "controller", str(self.controller))
        object.__setattr__(self, "scenario", str(self.scenario))

    @classmethod
    def from_result(cls, result: Any, params: Params | None = None) -> Episode:
        """Adapt a :class:`rps3_mj.sim.results.Result` (or a dict with its field names).

        Uses ``t`` (n,), ``x`` and ``x_ref`` (n, 3) [phi, theta, Zc] (full poses via
        :func:`kinematics.full_pose`), ``F`` (n, 3), ``e`` (n, 3) and the labels
        ``metadata["controller"]``, ``metadata["scenario"]``. Trailing samples with non-finite
        ``x`` or ``x_ref`` (a diverged run) are dropped.

        Args:
            result: the result.
            params: geometry for the full poses; default :class:`Params` (the videos re-derive
                the poses from ``x`` with the scene's geometry anyway).
        """
        p = Params() if params is None else params
        get = (
            (lambda k: result.get(k))
            if isinstance(result, dict)
            else (lambda k: getattr(result, k, None))
        )
        missing = [k for k in ("t", "x", "x_ref", "F") if get(k) is None]
        if missing:
            raise ValueError(f"result lacks the field(s) {missing}")
        meta = get("metadata")
        if isinstance(meta, (str, bytes, np.ndarray)):
            meta = json.loads(_label(meta) or "{}")
        meta = meta or {}
        t = np.asarray(get("t"), dtype=float)
        x = np.asarray(get("x"), dtype=float)
        x_ref = np.asarray(get("x_ref"), dtype=float)
        ok = np.isfinite(t) & np.all(np.isfinite(x), axis=-1) & np.all(np.isfinite(x_ref), axis=-1)
        n = int(np.argmin(ok)) if not ok.all() else ok.shape[0]  # first bad sample
        if n == 0:
            raise ValueError("result has no finite sample to render")
        e = get("e")
        return cls(
            t=t[:n],
            q=kin.full_pose(x[:n], p),
            q_ref=kin.full_pose(x_ref[:n], p),
            F=np.asarray(get("F"), dtype=float)[:n],
            error=None if e is None else np.asarray(e, dtype=float)[:n],
            controller=_label(meta.get("controller", get("controller"))).upper(),
            scenario=_label(meta.get("scenario", get("scenario"))),
        )


def _label(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, np.ndarray):
        value = value.item() if value.ndim == 0 else " ".join(map(str, value.ravel()))
    if isinstance(value, bytes):
        value = value.decode()
    return str(value)


def frame_times(
    t0: float, t1: float, fps: float = DEFAULT_FPS, slowmo: float = 1.0
) -> NDArray[np.float64]:
    """Simulation times (s) of the video frames.

    Frame k shows simulation time ``t0 + k / (fps * slowmo)``, for k = 0 .. floor((t1 - t0) *
    fps * slowmo): the first and the last sample are shown, and one video second covers
    ``1 / slowmo`` simulated seconds (``slowmo = 2`` plays at half speed).
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if not (np.isfinite(slowmo) and slowmo > 0):
        raise ValueError(f"slowmo must be positive, got {slowmo!r}")
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 >= t0):
        raise ValueError(f"need finite t0 <= t1, got {t0!r}, {t1!r}")
    rate = fps * slowmo
    n = int(np.floor((t1 - t0) * rate + 1e-9)) + 1  # 1e-9: t1 - t0 = k / rate up to rounding
    return t0 + np.arange(n) / rate


def force_colors(F: ArrayLike, f_max: float) -> NDArray[np.float32]:
    """RGBA (..., 4) of leg forces ``F`` (N) on the diverging colormap over [-f_max, f_max]."""
    u = np.clip(np.nan_to_num(np.asarray(F, dtype=float)) / f_max, -1.0, 1.0)
    rgb = np.stack([np.interp(u, _CMAP_X, _CMAP_RGB[:, c]) for c in range(3)], axis=-1)
    return np.concatenate([rgb, np.ones(rgb.shape[:-1] + (1,))], axis=-1).astype(np.float32)


def parse_size(text: str | Sequence[int]) -> tuple[int, int]:
    """``"1280x720"`` (or a pair) -> (width, height); both positive and even (H.264 yuv420p)."""
    if isinstance(text, str):
        parts = text.lower().replace(" ", "").split("x")
        try:
            w, h = (int(p) for p in parts)
        except ValueError:
            raise ValueError(
                f"size must look like WIDTHxHEIGHT, e.g. 1280x720, got {text!r}"
            ) from None
    else:
        w, h = (int(v) for v in text)
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise ValueError(f"width and height must be positive and even (H.264 yuv420p), got {w}x{h}")
    return w, h


def size_arg(text: str) -> tuple[int, int]:
    """:func:`parse_size` for argparse: its message reaches the user (``--size 641x360``:
    "width and height must be positive and even ...")."""
    import argparse

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_arg(what: str, unit: str = "") -> Callable[[str], float]:
    def convert(text: str) -> float:
        import argparse

        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} must be a number{unit}, got {text!r}"
            ) from None
        if not (np.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{what} must be finite and > 0{unit}, got {text!r}")
        return v

    convert.__name__ = what
    return convert


def _count_arg(text: str) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def scene_cameras(model: mujoco.MjModel | None = None) -> list[str]:
    """Camera names of the scene (default ``models/scene.xml``, loaded bare: names only)."""
    if model is None:
        from rps3_mj.mj.loader import MODEL_DIR

        path = MODEL_DIR / "scene.xml"
        if not path.is_file():
            load(path)  # raises the loader's FileNotFoundError with its explanation
        model = mujoco.MjModel.from_xml_path(os.fspath(path))
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def check_video_request(
    *,
    duration: float,
    panels: int = 1,
    fps: float = DEFAULT_FPS,
    size: str | Sequence[int] = DEFAULT_SIZE,
    camera: str = DEFAULT_CAMERA,
    slowmo: float = 1.0,
    out: str | os.PathLike[str] | None = None,
    max_frames: int | None = DEFAULT_MAX_FRAMES,
    model: mujoco.MjModel | None = None,
) -> int:
    """Check a video request before any work is done; returns the number of frames.

    Checks the frame rate and slow motion, the size (even, at least 16 px per panel, within
    :func:`max_frame_size` of this OpenGL), the camera (a camera of the scene), the file suffix
    (:data:`VIDEO_SUFFIXES`) and the frame count (``duration * fps * slowmo + 1`` at most
    ``max_frames``; ``None``: no limit).

    Args:
        duration: simulated time span to show (s).

    Raises:
        ValueError: what is wrong, with the numbers (e.g. the frames a request needs).
        GLBackendError: no OpenGL context can be created.
    """
    width, height = parse_size(size)
    if out is not None:
        suffix = Path(out).suffix.lower()
        if suffix not in VIDEO_SUFFIXES:
            raise ValueError(
                f"video file {os.fspath(out)!r} must end in "
                f"{' or '.join(VIDEO_SUFFIXES)} (H.264 containers), got "
                f"{suffix or 'no suffix'!r}"
            )
    t = frame_times(0.0, 0.0, fps, slowmo)  # checks fps and slowmo
    del t
    frames = int(np.floor(float(duration) * fps * slowmo + 1e-9)) + 1
    if max_frames is not None and frames > max_frames:
        raise ValueError(
            f"the video would have {frames:,} frames ({duration:g} s x {fps:g} fps "
            f"x slowmo {slowmo:g}); the limit is {max_frames:,} "
            f"(--max-frames N to raise it)"
        )
    if width // panels < 16:
        raise ValueError(f"width {width} is too small for {panels} panels (16 px each)")
    cams = scene_cameras(model)
    if camera not in cams:
        raise ValueError(f"camera {camera!r} not in the scene; cameras: {', '.join(cams)}")
    limit = max_frame_size()
    if width > limit[0] or height > limit[1]:
        raise ValueError(
            f"size {width}x{height} exceeds the offscreen buffer this OpenGL can "
            f"allocate (at most {limit[0]}x{limit[1]} pixels)"
        )
    return frames


def ghost_scale(extent: ArrayLike, inflate: ArrayLike = GHOST_INFLATE) -> NDArray[np.float64]:
    """Per-axis scale (3,) of a ghost geom in its own frame: ``inflate[2]`` along the axis of
    smallest ``extent`` (the plate's normal), ``inflate[0]`` along the two others.

    Args:
        extent: (3,) size of the geom along its local axes (m), e.g. the mesh's bounding box.
        inflate: (in-plane, in-plane, normal) factors, default :data:`GHOST_INFLATE`.
    """
    ext = np.asarray(extent, dtype=float).reshape(3)
    inf = np.asarray(inflate, dtype=float).reshape(3)
    scale = np.full(3, inf[0])
    scale[int(np.argmin(ext))] = inf[2]
    return scale


def _geom_extent(m: mujoco.MjModel, g: int) -> NDArray[np.float64]:
    """(3,) extent of geom ``g`` along its local axes (m): mesh bounding box, or 2 x size."""
    mesh = int(m.geom_dataid[g])
    if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH) and mesh >= 0:
        a, n = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
        v = np.asarray(m.mesh_vert[a : a + n], dtype=float)
        return v.max(axis=0) - v.min(axis=0)
    return 2.0 * np.asarray(m.geom_size[g], dtype=float)


# ----------------------------------------------------------------------------------------------
# frame renderer


def _font_scale(height: int) -> int:
    if height <= 300:
        return int(mujoco.mjtFontScale.mjFONTSCALE_100)
    if height <= 800:
        return int(mujoco.mjtFontScale.mjFONTSCALE_150)
    return int(mujoco.mjtFontScale.mjFONTSCALE_200)


def _simplify_materials(m: mujoco.MjModel) -> None:
    """Replace every material's texture by its mean colour and drop its reflectance (in place)."""
    for mat in range(m.nmat):
        texids = np.atleast_1d(m.mat_texid[mat])
        texids = texids[texids >= 0]
        if texids.size:
            tex = int(texids[0])
            adr, nc = int(m.tex_adr[tex]), int(m.tex_nchannel[tex])
            npix = int(m.tex_width[tex] * m.tex_height[tex])
            pix = np.asarray(m.tex_data[adr : adr + npix * nc]).reshape(npix, nc)[:, :3]
            m.mat_rgba[mat, :3] = m.mat_rgba[mat, :3] * pix.mean(axis=0) / 255.0
        m.mat_texid[mat] = -1
        m.mat_reflectance[mat] = 0.0


def drop_unused_gl_resources(m: mujoco.MjModel) -> None:
    """Shrink what ``MjrContext`` uploads but a FAST frame never samples (in place; the
    :class:`FrameRenderer` does it to its private copy of the model with ``Quality.FAST``).

    After ``_simplify_materials`` no material references a texture, and FAST scenes draw no
    skybox and no shadows; yet ``mjr_makeContext`` uploads every texture (with mipmaps) and
    allocates the shadow map (``shadowsize`` squared, 4096 x 4096 by default). On Mesa llvmpipe
    that is most of a context's creation time (~0.25 s of ~0.3 s at 640x480, measured by
    ``validate/bench_render.py``). Each texture becomes its first texel (a cube/skybox texture
    1 x 6, its six faces) and the shadow map 1 x 1: the frames are pixel-identical
    (tests/test_render.py compares them with a context that uploads everything).
    """
    for tex in range(m.ntex):
        cube = int(m.tex_type[tex]) in (
            int(mujoco.mjtTexture.mjTEXTURE_CUBE),
            int(mujoco.mjtTexture.mjTEXTURE_SKYBOX),
        )
        m.tex_width[tex] = 1
        m.tex_height[tex] = 6 if cube else 1
    m.vis.quality.shadowsize = 1


def _gl_flush_function() -> Callable[[], None] | None:
    """``glFlush`` of the current context (PyOpenGL), or None if it cannot be bound: then a
    frame's rasterization starts at ``mjr_readPixels`` instead (same pixels, less overlap)."""
    try:
        from OpenGL import GL

        gl_flush, gl_error = GL.glFlush, GL.GLError
        try:
            gl_flush()
        except gl_error:
            pass
    except Exception:  # noqa: BLE001 - no PyOpenGL for this platform: nothing to overlap
        return None

    def flush() -> None:
        try:
            gl_flush()
        except gl_error:  # PyOpenGL reports an error flag an earlier call left; flushed anyway
            pass

    return flush


@dataclass
class _Panel:
    data: mujoco.MjData
    scene: mujoco.MjvScene
    rect: mujoco.MjrRect
    camera: mujoco.MjvCamera


class FrameRenderer:
    """Offscreen renderer of rps3 frames, one panel per simulation, side by side.

    Holds a private copy of the model (leg colours, ghost pose and render quality are changed on
    it), one ``MjData`` and ``MjvScene`` per panel, and an OpenGL context; use it as a context
    manager or call :meth:`close`.

    Args:
        model: an rps3 scene (with the mocap body :data:`GHOST_BODY`, the leg geoms and the named
            camera); default :func:`rps3_mj.mj.loader.load` of ``models/scene_massless.xml``.
        width, height: size of the whole frame (pixels); the panels split the width.
        panels: number of panels (simulations shown side by side).
        camera: camera name of the scene (e.g. ``"iso"``, ``"side"``, ``"track"``).
        f_max: force magnitude (N) at the ends of the colormap, > 0.
        overlay: draw the text overlay and colour bar.
        params: parameters the poses refer to; default :func:`rps3_mj.mj.loader.params_from_model`.
        quality: :class:`Quality` (``"fast"`` default, or ``"full"``).
    """

    def __init__(
        self,
        model: mujoco.MjModel | None = None,
        *,
        width: int = DEFAULT_SIZE[0],
        height: int = DEFAULT_SIZE[1],
        panels: int = 1,
        camera: str = DEFAULT_CAMERA,
        f_max: float = 500.0,
        overlay: bool = True,
        params: Params | None = None,
        quality: Quality | str = Quality.FAST,
    ) -> None:
        if panels < 1:
            raise ValueError(f"panels must be >= 1, got {panels}")
        width, height = parse_size((width, height))
        if not (np.isfinite(f_max) and f_max > 0):
            raise ValueError(f"f_max must be positive (N), got {f_max!r}")
        self._ctx: Any = None
        self._con: Any = None
        src = load() if model is None else model
        m = copy.deepcopy(src)
        self.model = m
        self.params = params_from_model(m) if params is None else params
        self.width, self.height, self.f_max, self.overlay = width, height, float(f_max), overlay

        cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
            raise ValueError(f"camera {camera!r} not in the scene; cameras: {names}")
        ghost = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, GHOST_BODY)
        if ghost < 0 or m.body_mocapid[ghost] < 0:
            raise ValueError(
                f"the scene has no mocap body {GHOST_BODY!r} (the reference ghost); "
                "use models/scene.xml or models/scene_massless.xml"
            )
        self._ghost_mocap = int(m.body_mocapid[ghost])
        #: per ghost geom id: its drawn scale (3,) in the geom's own frame (:func:`ghost_scale`)
        self.ghost_scales: dict[int, NDArray[np.float64]] = {
            g: ghost_scale(_geom_extent(m, g)) for g in range(m.ngeom) if m.geom_bodyid[g] == ghost
        }
        self._ghost_body = ghost
        self._platform_body = ModelIndex.of(m).platform  # the one named index per model
        self._leg_geoms: list[list[int]] = []
        for geom_names in LEG_GEOMS:
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geom_names]
            if min(ids) < 0:
                raise ValueError(f"the scene lacks the leg geoms {geom_names}")
            self._leg_geoms.append(ids)
        for ids in self._leg_geoms:
            m.geom_matid[ids] = -1  # so that geom_rgba (not the material) gives the colour

        self.quality = Quality(quality)
        if self.quality is Quality.FAST:
            _simplify_materials(m)
            m.vis.quality.offsamples = 0  # no multisampling
            drop_unused_gl_resources(m)
        # the framebuffer exactly the frame size (the scene's offwidth/offheight do not limit)
        m.vis.global_.offwidth = width
        m.vis.global_.offheight = height

        # the base frame in world coordinates (the scene may place the robot anywhere)
        d0 = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d0)
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
        self._base_pos = d0.xpos[base].copy() if base >= 0 else np.zeros(3)
        self._base_R = d0.xmat[base].reshape(3, 3).copy() if base >= 0 else np.eye(3)

        self._ctx, self._con, self.backend = _create_gl(width, height, m, _font_scale(height))
        self._option = mujoco.MjvOption()
        bounds = np.linspace(0, width, panels + 1).round().astype(int)
        self._panels: list[_Panel] = []
        for i in range(panels):
            scene = mujoco.MjvScene(m, maxgeom=1000)
            if self.quality is Quality.FAST:
                for flag in (
                    mujoco.mjtRndFlag.mjRND_SHADOW,
                    mujoco.mjtRndFlag.mjRND_REFLECTION,
                    mujoco.mjtRndFlag.mjRND_SKYBOX,
                    mujoco.mjtRndFlag.mjRND_HAZE,
                    mujoco.mjtRndFlag.mjRND_FOG,
                ):
                    scene.flags[flag] = 0
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cam_id
            rect = mujoco.MjrRect(int(bounds[i]), 0, int(bounds[i + 1] - bounds[i]), height)
            self._panels.append(_Panel(mujoco.MjData(m), scene, rect, cam))
        self._bars = [self._colorbar_layout(p.rect) for p in self._panels]
        self._raw = np.empty((height, width, 3), dtype=np.uint8)
        self.frame = np.empty((height, width, 3), dtype=np.uint8)
        self._full_rect = mujoco.MjrRect(0, 0, width, height)
        self._gl_flush = _gl_flush_function()
        self.seconds: dict[str, float] = {"state": 0.0, "render": 0.0, "overlay": 0.0}

    # -- lifecycle
    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._con is not None:
            self._con.free()
            self._con = None
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:  # noqa: BLE001, S110 - __del__ must not raise
            pass

    @property
    def panels(self) -> int:
        return len(self._panels)

    def data(self, panel: int = 0) -> mujoco.MjData:
        """The ``MjData`` of a panel (its state is that of the last drawn frame)."""
        return self._panels[panel].data

    # -- one frame
    def set_state(self, panel: int, q: ArrayLike, q_ref: ArrayLike, F: ArrayLike) -> None:
        """Pose the robot of ``panel`` at ``q`` (6,), the ghost at ``q_ref`` (6,), colour the legs
        by ``F`` (3,) (N), and update the panel's scene.

        ``q`` must lie on the constraint manifold (use :func:`kinematics.full_pose`).
        """
        t0 = perf_counter()
        p = self._panels[panel]
        m, d = self.model, p.data
        q_ref = np.asarray(q_ref, dtype=float)
        d.mocap_pos[self._ghost_mocap] = self._base_pos + self._base_R @ q_ref[:3]
        d.mocap_quat[self._ghost_mocap] = quat_from_matrix(self._base_R @ kin.rotation(q_ref[3:6]))
        set_state(m, d, q, np.zeros(3), params=self.params)  # runs mj_forward
        rgba = force_colors(F, self.f_max)
        for ids, c in zip(self._leg_geoms, rgba, strict=True):
            m.geom_rgba[ids] = c
        mujoco.mjv_updateScene(
            m, d, self._option, None, p.camera, mujoco.mjtCatBit.mjCAT_ALL, p.scene
        )
        self._inflate_ghost(p.scene)
        self.seconds["state"] += perf_counter() - t0

    def _inflate_ghost(self, scene: mujoco.MjvScene) -> None:
        """Scale the ghost's drawn geoms by :attr:`ghost_scales` about their centres.

        The ghost is a copy of the platform mesh; when tracking is good it coincides with the
        platform and the coplanar faces z-fight (stripes). Drawn slightly larger (mostly along
        the plate's normal), it encloses the platform instead. mjr_render applies the geom's
        ``mat`` (columns = the geom's local axes in world coordinates) as given, so scaling its
        columns scales the drawn mesh along those axes (visual only; data.xpos etc. are
        untouched).
        """
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in self.ghost_scales:
                mat = np.asarray(g.mat, dtype=float).reshape(3, 3)
                g.mat = (mat * self.ghost_scales[g.objid][None, :]).astype(np.float32)

    def render(self, texts: Sequence[tuple[str, str, str, str]] | None = None) -> NDArray[np.uint8]:
        """Render all panels (after :meth:`set_state` of each) and return the frame.

        The same as :meth:`draw` then :meth:`read`.

        Args:
            texts: per panel ``(top_left_labels, top_left_values, bottom_left_labels,
                bottom_left_values)`` for MuJoCo's overlay (newline-separated lines); ignored
                when the renderer was made with ``overlay=False``.

        Returns:
            (height, width, 3) uint8 RGB, row 0 at the top; a buffer reused by the next call.
        """
        self.draw(texts)
        return self.read()

    def draw(self, texts: Sequence[tuple[str, str, str, str]] | None = None) -> None:
        """Issue the OpenGL commands of a frame (panels, then the overlay, see :meth:`render`)
        and flush them, without waiting for the pixels: a software renderer (Mesa llvmpipe)
        rasterizes on its own threads meanwhile, so the caller can prepare the next frame
        (:meth:`set_state`, which does not touch OpenGL) before :meth:`read`."""
        t0 = perf_counter()
        for p in self._panels:
            mujoco.mjr_render(p.rect, p.scene, self._con)
        t1 = perf_counter()
        if self.overlay and texts is not None:
            for i, (p, (tl1, tl2, bl1, bl2)) in enumerate(zip(self._panels, texts, strict=True)):
                mujoco.mjr_overlay(
                    mujoco.mjtFont.mjFONT_NORMAL,
                    mujoco.mjtGridPos.mjGRID_TOPLEFT,
                    p.rect,
                    tl1,
                    tl2,
                    self._con,
                )
                mujoco.mjr_overlay(
                    mujoco.mjtFont.mjFONT_NORMAL,
                    mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                    p.rect,
                    bl1,
                    bl2,
                    self._con,
                )
                self._colorbar(i)
        if self._gl_flush is not None:
            self._gl_flush()
        t2 = perf_counter()
        self.seconds["render"] += t1 - t0
        self.seconds["overlay"] += t2 - t1

    def read(self, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """The pixels of the last :meth:`draw` (waits for OpenGL to finish them).

        Args:
            out: (height, width, 3) uint8 C-contiguous array to write the frame into; default
                a buffer of the renderer, reused by the next call.

        Returns:
            ``out`` (or that buffer): RGB, row 0 at the top.
        """
        t0 = perf_counter()
        frame = self.frame if out is None else out
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"out must be a ({self.height}, {self.width}, 3) uint8 array, got "
                f"{frame.shape} {frame.dtype}"
            )
        mujoco.mjr_readPixels(self._raw, None, self._full_rect, self._con)
        np.copyto(frame, self._raw[::-1])  # OpenGL rows start at the bottom
        # llvmpipe executes GL commands lazily: the overlay's cost lands partly in readPixels.
        self.seconds["render"] += perf_counter() - t0
        return frame

    def _colorbar_layout(
        self, rect: mujoco.MjrRect
    ) -> tuple[list[tuple[Any, float, float, float]], Any]:
        """The colour bar of a panel (static): its bands ``(MjrRect, r, g, b)`` and the label
        rectangle. Computed once per panel, drawn every frame by ``_colorbar``."""
        bar_w = max(8, rect.width // 60)
        bar_h = rect.height // 3
        x = rect.left + rect.width - bar_w - max(6, rect.width // 80)
        y = rect.bottom + (rect.height - bar_h) // 2
        bands = 24
        u = -1.0 + 2.0 * (np.arange(bands) + 0.5) / bands
        colors = force_colors(u * self.f_max, self.f_max)
        rects = []
        for k in range(bands):
            y0 = y + (k * bar_h) // bands
            y1 = y + ((k + 1) * bar_h) // bands
            r, g, b, _ = (float(c) for c in colors[k])
            rects.append((mujoco.MjrRect(x, y0, bar_w, y1 - y0), r, g, b))
        label = mujoco.MjrRect(rect.left, y - 4 * bar_w, x - rect.left + bar_w, bar_h + 8 * bar_w)
        return rects, label

    def _colorbar(self, panel: int) -> None:
        """Vertical force colour bar at the right edge of a panel, labelled in N."""
        rects, label = self._bars[panel]
        for r, red, green, blue in rects:
            mujoco.mjr_rectangle(r, red, green, blue, 1.0)
        mujoco.mjr_overlay(
            mujoco.mjtFont.mjFONT_NORMAL,
            mujoco.mjtGridPos.mjGRID_TOPRIGHT,
            label,
            f"F +{self.f_max:.0f} N",
            "",
            self._con,
        )
        mujoco.mjr_overlay(
            mujoco.mjtFont.mjFONT_NORMAL,
            mujoco.mjtGridPos.mjGRID_BOTTOMRIGHT,
            label,
            f"F -{self.f_max:.0f} N",
            "",
            self._con,
        )

    def project(self, points: ArrayLike, panel: int = 0) -> NDArray[np.float64]:
        """Pixel coordinates (..., 2) ``(column, row)`` (row 0 at the top) of world points
        (..., 3) (m) in ``panel``, with the camera of its last :meth:`set_state`."""
        p = self._panels[panel]
        # scene.camera[0] and [1] are the two eyes (+-ipd/2 along the camera's right); a mono
        # image is drawn from their average (mjr_render), ~3% of the half width to the side
        cam = mujoco.mjv_averageCamera(p.scene.camera[0], p.scene.camera[1])
        pts = np.asarray(points, dtype=float)
        fwd = np.asarray(cam.forward, dtype=float)
        up = np.asarray(cam.up, dtype=float)
        right = np.cross(fwd, up)
        rel = pts - np.asarray(cam.pos, dtype=float)
        z = rel @ fwd
        x = rel @ right / z * cam.frustum_near
        y = rel @ up / z * cam.frustum_near
        half_h = 0.5 * (cam.frustum_top - cam.frustum_bottom)
        half_w = half_h * p.rect.width / p.rect.height  # MuJoCo matches the viewport's aspect
        u = (x - cam.frustum_center) / half_w  # -1 .. 1 left to right
        v = (y - 0.5 * (cam.frustum_top + cam.frustum_bottom)) / half_h  # -1 .. 1 bottom to top
        col = p.rect.left + 0.5 * (u + 1.0) * p.rect.width
        row = self.height - (p.rect.bottom + 0.5 * (v + 1.0) * p.rect.height)
        return np.stack([col, row], axis=-1)

    def body_position(self, name: str, panel: int = 0) -> NDArray[np.float64]:
        """World position (3,) (m) of a body of the last drawn frame of ``panel``."""
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"no body named {name!r}")
        return self._panels[panel].data.xpos[bid].copy()


# ----------------------------------------------------------------------------------------------
# video


@dataclass(frozen=True)
class RenderStats:
    """What :func:`render_video` did and how long each stage took.

    Attributes:
        path: the mp4 written.
        frames: number of frames.
        fps: frames per video second.
        size: (width, height) in pixels.
        backend: OpenGL backend used (``"egl"``, ``"osmesa"``...).
        seconds: wall time (s) per stage: ``state`` (interpolation, set_state, scene update),
            ``render`` (mjr_render + readPixels), ``overlay`` (text and colour bar commands),
            ``encode`` (handing frames to ffmpeg; blocks when ffmpeg falls behind), ``total``.
    """

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]
    backend: str
    seconds: dict[str, float] = field(default_factory=dict)

    def ms_per_frame(self) -> dict[str, float]:
        """Milliseconds per frame of each stage of :attr:`seconds`."""
        return {k: 1e3 * v / max(self.frames, 1) for k, v in self.seconds.items()}


def overlay_texts(ep: Episode, t: float, F: ArrayLike, e: ArrayLike) -> tuple[str, str, str, str]:
    """The overlay of one panel at time ``t`` (s) with leg forces ``F`` (3,) (N) and tracking
    error ``e`` (3,) (rad, rad, m): ``(top labels, top values, bottom labels, bottom values)``,
    newline-separated; errors in mrad, mrad, mm with 3 significant figures."""
    F = np.asarray(F, dtype=float)
    e = np.asarray(e, dtype=float)
    top1 = "time\ncontroller\nscenario"
    top2 = f"{t:7.3f} s\n{ep.controller or '-'}\n{ep.scenario or '-'}"
    bot1 = "e phi\ne theta\ne Zc\nF1  F2  F3"
    bot2 = (
        f"{_sig3(1e3 * e[0])} mrad\n{_sig3(1e3 * e[1])} mrad\n"
        f"{_sig3(1e3 * e[2])} mm\n{F[0]:.0f}  {F[1]:.0f}  {F[2]:.0f} N"
    )
    return top1, top2, bot1, bot2


def _sig3(v: float) -> str:
    """``v`` with 3 significant figures and a sign (``+2.32e-04``, ``-12.5``), never a bare
    ``-0.000`` for a small nonzero error."""
    if not np.isfinite(v):
        return "     n/a"
    if v == 0.0:
        return "       0"
    text = f"{v:+#.3g}"
    return f"{text.rstrip('.') if text.endswith('.') else text:>9}"


def _interp(
    t_frames: NDArray[np.float64], t: NDArray[np.float64], a: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear interpolation of the columns of ``a`` (n, k) at ``t_frames``; held at the ends."""
    if t.shape[0] == 1:
        return np.repeat(a, t_frames.shape[0], axis=0)
    return np.stack([np.interp(t_frames, t, a[:, j]) for j in range(a.shape[1])], axis=1)


class FrameEncoder:
    """libx264 in ffmpeg (``imageio_ffmpeg.write_frames``) driven from a thread of its own.

    The thread starts ffmpeg and writes the frames into its pipe, so the caller's rendering of
    the next frame overlaps the write (which blocks whenever ffmpeg is busy). Frames travel in
    a pool of ``buffers`` arrays: :meth:`buffer` hands out a free one (waiting while all are
    queued), :meth:`put` queues it, :meth:`finish` closes the file, :meth:`abort` kills ffmpeg.
    An error of the thread (e.g. ffmpeg gone) is raised in the caller by the next call.
    The bytes ffmpeg receives are those of the synchronous ``writer.send(frame)`` loop this
    replaced: the video is the same.
    """

    _ABORT = object()

    def __init__(
        self,
        path: Path,
        size: tuple[int, int],
        *,
        fps: float,
        crf: int,
        preset: str,
        buffers: int = 3,
    ) -> None:
        import queue
        import threading

        self._free: queue.Queue[Any] = queue.Queue()
        self._todo: queue.Queue[Any] = queue.Queue()
        for _ in range(buffers):
            self._free.put(np.empty((size[1], size[0], 3), dtype=np.uint8))
        self.error: BaseException | None = None
        self._aborting = False
        args = (str(path), size, fps, crf, preset)
        self._thread = threading.Thread(
            target=self._run, args=args, name="rps3-ffmpeg", daemon=True
        )
        self._thread.start()

    def _run(self, path: str, size: tuple[int, int], fps: float, crf: int, preset: str) -> None:
        import queue

        import imageio_ffmpeg

        writer = imageio_ffmpeg.write_frames(
            path,
            size,
            fps=fps,
            codec="libx264",
            quality=None,
            macro_block_size=2,
            output_params=["-crf", str(int(crf)), "-preset", preset],
            ffmpeg_log_level="error",
        )
        try:
            writer.send(None)  # start ffmpeg
            while True:
                # poll: a signal that interrupts the caller inside Queue.put can lose the
                # wake-up (threading.Condition is not safe against asynchronous exceptions);
                # the abort flag is then seen within 0.1 s instead of never
                try:
                    item = self._todo.get(timeout=0.1)
                except queue.Empty:
                    if self._aborting:
                        raise KeyboardInterrupt from None
                    continue
                if item is self._ABORT or self._aborting:
                    raise KeyboardInterrupt
                if item is None:
                    writer.close()  # waits for ffmpeg to finish the file
                    return
                writer.send(item)
                self._free.put(item)
        except BaseException as err:  # noqa: BLE001 - handed to the caller
            if self.error is None:
                self.error = err
            try:  # stop ffmpeg without waiting (imageio kills it on KeyboardInterrupt)
                writer.throw(KeyboardInterrupt)
            except BaseException:  # noqa: BLE001, S110 - the generator re-raises what it is given
                pass
            self._free.put(None)  # wake a caller waiting for a buffer

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error

    def buffer(self) -> NDArray[np.uint8]:
        """A free (height, width, 3) uint8 frame buffer."""
        self._raise()
        buf = self._free.get()
        if buf is None:
            self._raise()
            raise RuntimeError("the ffmpeg writer stopped")  # pragma: no cover
        return buf

    def put(self, frame: NDArray[np.uint8]) -> None:
        """Queue a frame obtained from :meth:`buffer`."""
        self._raise()
        self._todo.put(frame)

    def finish(self) -> None:
        """Write the queued frames, close the file and wait for ffmpeg."""
        self._todo.put(None)
        self._thread.join()
        self._raise()

    def abort(self) -> None:
        """Kill ffmpeg (idempotent); the file it was writing is incomplete."""
        if self._thread.is_alive():
            if self.error is None:
                self.error = RuntimeError("aborted")
            self._aborting = True
            self._todo.put(self._ABORT)
            self._thread.join()


def render_video(
    episodes: Episode | Sequence[Episode],
    out: str | os.PathLike[str],
    *,
    fps: float = DEFAULT_FPS,
    size: str | Sequence[int] = DEFAULT_SIZE,
    camera: str = DEFAULT_CAMERA,
    slowmo: float = 1.0,
    model: mujoco.MjModel | None = None,
    f_max: float | None = None,
    overlay: bool = True,
    quality: Quality | str = Quality.FAST,
    crf: int = 23,
    preset: str = "veryfast",
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = True,
    max_frames: int | None = None,
) -> RenderStats:
    """Render one simulation, or several side by side, into an H.264 mp4.

    Frames are streamed to ffmpeg as they are rendered. Frame k shows simulation time
    ``t0 + k / (fps * slowmo)`` (see :func:`frame_times`); samples are linearly interpolated
    (poses re-projected on the constraint manifold with :func:`kinematics.full_pose`); a
    simulation shorter than the longest holds its last sample.

    Args:
        episodes: one :class:`Episode` or a sequence of them (one panel each, left to right).
        out: the video path, ending in one of :data:`VIDEO_SUFFIXES` (``.mp4``...); parent
            folders are created. Written to a temporary name in the same folder and renamed
            when complete: a failed or interrupted render leaves no file under ``out`` and an
            existing ``out`` untouched.
        fps: frames per video second.
        size: (width, height) or ``"WxH"`` of the whole video (pixels, even).
        camera: camera of the scene (``"iso"``, ``"side"``, ``"track"``).
        slowmo: slow-motion factor (2 = half speed); 1 = real time.
        model: the scene; default ``models/scene_massless.xml`` via :func:`rps3_mj.mj.loader.load`.
        f_max: force (N) at the ends of the colormap; default the largest ``|F|`` of all episodes.
        overlay: draw the text overlay and the colour bar.
        quality: :class:`Quality`, ``"fast"`` (default) or ``"full"``.
        crf, preset: libx264 quality (lower crf = better, 23 = ffmpeg's default) and speed.
        progress: called as ``progress(frames_done, frames_total)`` after every frame.
        overwrite: replace an existing ``out`` (default); ``False`` raises
            ``FileExistsError``.
        max_frames: refuse (``ValueError``) a video of more frames; ``None``: no limit.

    Returns:
        :class:`RenderStats` with the path, frame count and time per stage.

    Raises:
        ValueError: bad arguments (size, fps, camera, episode arrays).
        GLBackendError: no OpenGL context (the message says what to install).
    """
    eps = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if not eps:
        raise ValueError("episodes must hold at least one Episode, got none")
    width, height = parse_size(size)
    if width // len(eps) < 16:
        raise ValueError(f"width {width} is too small for {len(eps)} panels")
    suffix = Path(out).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"video file {os.fspath(out)!r} must end in "
            f"{' or '.join(VIDEO_SUFFIXES)} (H.264 containers), got "
            f"{suffix or 'no suffix'!r}"
        )
    t_lo, t_hi = min(float(e.t[0]) for e in eps), max(float(e.t[-1]) for e in eps)
    if max_frames is not None:
        n_req = int(np.floor((t_hi - t_lo) * fps * slowmo + 1e-9)) + 1
        if n_req > max_frames:
            raise ValueError(
                f"the video would have {n_req:,} frames ({t_hi - t_lo:g} s x "
                f"{fps:g} fps x slowmo {slowmo:g}); the limit is {max_frames:,}"
            )
    t_frames = frame_times(t_lo, t_hi, fps, slowmo)
    if f_max is None:
        finite = [np.abs(e.F[np.isfinite(e.F)]) for e in eps]
        f_max = max([float(f.max()) for f in finite if f.size] + [0.0]) or 1.0
    path = Path(out)
    if not overwrite and path.exists():
        raise FileExistsError(f"{path} already exists; not replaced")
    n = t_frames.shape[0]
    seconds = {"encode": 0.0}
    t_start = perf_counter()
    with atomic_path(path, overwrite=overwrite) as tmp:
        # ffmpeg starts on its own thread while the OpenGL context is made, and is fed from it:
        # rendering frame k+1 overlaps writing frame k into ffmpeg's pipe
        encoder = FrameEncoder(tmp, (width, height), fps=float(fps), crf=crf, preset=preset)
        try:
            with FrameRenderer(
                model,
                width=width,
                height=height,
                panels=len(eps),
                camera=camera,
                f_max=f_max,
                overlay=overlay,
                quality=quality,
            ) as fr:
                t0 = perf_counter()
                frames = []
                for ep in eps:
                    assert ep.error is not None  # filled by Episode.__post_init__
                    x = _interp(t_frames, ep.t, ep.q[:, list(kin.X_INDEX)])
                    x_ref = _interp(t_frames, ep.t, ep.q_ref[:, list(kin.X_INDEX)])
                    # the reference's dependent coordinates come from the same closed form
                    frames.append(
                        (
                            kin.full_pose(x, fr.params),
                            kin.full_pose(x_ref, fr.params),
                            _interp(t_frames, ep.t, ep.F),
                            _interp(t_frames, ep.t, ep.error),
                        )
                    )
                fr.seconds["state"] += perf_counter() - t0

                def pose(k: int) -> list[tuple[str, str, str, str]]:
                    texts = []
                    for i, (ep, (q, q_ref, F, e)) in enumerate(zip(eps, frames, strict=True)):
                        fr.set_state(i, q[k], q_ref[k], F[k])
                        texts.append(overlay_texts(ep, float(t_frames[k]), F[k], e[k]))
                    return texts

                texts = pose(0)
                for k in range(n):
                    fr.draw(texts)
                    if k + 1 < n:  # the CPU work of the next frame while OpenGL rasterizes
                        texts = pose(k + 1)
                    t1 = perf_counter()
                    buf = encoder.buffer()  # blocks only when ffmpeg falls behind
                    seconds["encode"] += perf_counter() - t1
                    encoder.put(fr.read(buf))
                    if progress is not None:
                        progress(k + 1, n)
                t1 = perf_counter()
                encoder.finish()  # waits for ffmpeg to finish the file
                seconds["encode"] += perf_counter() - t1
                seconds.update(fr.seconds)
                backend = fr.backend
        except BaseException:
            encoder.abort()  # stop ffmpeg without waiting for a file nobody keeps
            raise
    seconds["total"] = perf_counter() - t_start
    return RenderStats(
        path=path, frames=n, fps=float(fps), size=(width, height), backend=backend, seconds=seconds
    )


# ----------------------------------------------------------------------------------------------
# Result / .npz adapter and the command-line hooks


def _load_result(path: str | os.PathLike[str]) -> Any:
    """A result saved by :meth:`rps3_mj.sim.results.Result.save` (the ``.npz``)."""
    from rps3_mj.sim.results import Result  # a sibling at the bottom layer; imported when needed

    return Result.load(path)


def render_result(
    results: Any | Sequence[Any],
    out: str | os.PathLike[str],
    *,
    params: Params | None = None,
    **kwargs: Any,
) -> RenderStats:
    """Render saved or in-memory results (one, or several side by side) into an mp4.

    Args:
        results: a ``Result``, a ``.npz`` path, or a sequence of them (panels left to right).
        out: the .mp4 path.
        params: parameters for the full poses (default :class:`Params`, the scene's geometry).
        **kwargs: keyword options of :func:`render_video` (fps, size, camera, slowmo, ...).
    """
    items = results if isinstance(results, (list, tuple)) else [results]
    eps = []
    for item in items:
        if isinstance(item, (str, os.PathLike)):
            item = _load_result(item)
        eps.append(item if isinstance(item, Episode) else Episode.from_result(item, params))
    return render_video(eps, out, **kwargs)


def add_render_arguments(parser: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the ``rps3 render`` arguments to ``parser``.

    Args:
        parser: the (sub)command parser.
        positional: add the positional ``results`` (one .npz, or two for side by side) and
            ``--out``; ``False`` adds only the video options (e.g. for ``rps3 simulate --video``).
    """
    if positional:
        parser.add_argument(
            "results",
            nargs="+",
            metavar="RESULT.npz",
            help="saved result(s); two or more render side by side",
        )
        parser.add_argument(
            "--out", "-o", required=True, metavar="VIDEO.mp4", help="the H.264 mp4 to write"
        )
    parser.add_argument(
        "--fps",
        type=_positive_arg("fps", " frames/s"),
        default=DEFAULT_FPS,
        help=f"video frame rate (default {DEFAULT_FPS:g})",
    )
    parser.add_argument(
        "--size",
        type=size_arg,
        default=DEFAULT_SIZE,
        metavar="WxH",
        help=f"video size in pixels, even numbers (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})",
    )
    parser.add_argument(
        "--camera",
        default=DEFAULT_CAMERA,
        help=f"camera of models/scene.xml: iso, side or track (default {DEFAULT_CAMERA})",
    )
    parser.add_argument(
        "--slowmo",
        type=_positive_arg("slowmo"),
        default=1.0,
        metavar="F",
        help="slow-motion factor, 2 = half speed (default 1, real time)",
    )
    parser.add_argument(
        "--force-range",
        type=_positive_arg("force range", " N"),
        default=None,
        metavar="N",
        help="leg force (N) at the ends of the colormap (default: largest |F|)",
    )
    parser.add_argument(
        "--quality",
        choices=[q.value for q in Quality],
        default="fast",
        help="fast (default: no shadows/reflections/textures) or full",
    )
    parser.add_argument("--no-overlay", action="store_true", help="no text overlay and colour bar")
    parser.add_argument(
        "--max-frames",
        type=_count_arg,
        default=DEFAULT_MAX_FRAMES,
        metavar="N",
        help="refuse a video of more frames, checked before anything runs "
        f"(default {DEFAULT_MAX_FRAMES:,}: ~1 h of rendering)",
    )


def render_options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The :func:`render_video` keyword options from arguments of :func:`add_render_arguments`."""
    return {
        "fps": args.fps,
        "size": args.size,
        "camera": args.camera,
        "slowmo": args.slowmo,
        "f_max": args.force_range,
        "overlay": not args.no_overlay,
        "quality": args.quality,
        "max_frames": getattr(args, "max_frames", DEFAULT_MAX_FRAMES),
    }


def render_from_args(
    args: argparse.Namespace, *, progress: Callable[[int, int], None] | None = None
) -> Path:
    """Run ``rps3 render`` from parsed arguments; returns the mp4 path.

    Pass ``progress=progress_printer(sys.stderr)`` for a progress bar (this function itself
    writes nothing but the video).
    """
    stats = render_result(
        [Path(p) for p in args.results],
        args.out,
        progress=progress,
        **render_options_from_args(args),
    )
    return stats.path
