"""The frame renderer: rps3 scenes drawn offscreen by MuJoCo, one panel per simulation.

What a frame shows: the real platform (pose ``q``), a translucent "ghost" of the reference pose
``q_ref`` (the mocap body ``ghost`` of ``models/scene.xml``, which does not change the dynamics),
the legs coloured by their actuator force on a diverging colormap (blue = pulling, grey = 0,
red = pushing; symmetric range ``[-F_max, F_max]`` shared by all panels), and an overlay with the
time (s), controller, scenario, leg forces (N), the current tracking error ``e = x - x_ref`` of
``x = (phi, theta, Zc)`` in mrad, mrad, mm with 3 significant figures, and, for a run that
diverged, when and why.

Each pose is written with :func:`rps3_mj.mj.state.set_state` (kinematics only, no stepping) and
every panel is rendered into one shared framebuffer (one viewport per panel, one
``glReadPixels``). Speed on a CPU-only machine (Mesa llvmpipe): with ``Quality.FAST``
shadows, reflections, skybox, haze and multisampling are off on the renderer's private copy of
the model; ``validate/bench_render.py`` measures the ms per frame. The OpenGL context comes from
:mod:`rps3_mj.outputs.gl_backend`.

Importing this module imports no mujoco (that happens at the first renderer).
Conventions (README, "Conventions"): SI units, radians, base frame XYZ (Z up, X toward P1), pose
``q = [Xc, Yc, Zc, phi, theta, psi]`` with ``T = Rx(phi) Ry(theta) Rz(psi)``, quaternions
``[w, x, y, z]``.
"""

from __future__ import annotations

import contextlib
import copy
import os
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.model.params import Params
from rps3_mj.outputs.episodes import Episode, first_bad_sample
from rps3_mj.outputs.gl_backend import create_context, gl_flush_function

if TYPE_CHECKING:  # pragma: no cover
    import mujoco

__all__ = [
    "DEFAULT_CAMERA",
    "DEFAULT_SIZE",
    "GHOST_INFLATE",
    "LEG_GEOMS",
    "OVERLAY_WIDTH_PX",
    "STATUS_LINE_CHARS",
    "FrameRenderer",
    "Quality",
    "drop_unused_gl_resources",
    "force_colors",
    "ghost_scale",
    "overlay_min_width",
    "overlay_texts",
    "parse_size",
    "scene_cameras",
]

#: Default video size (width, height) in pixels (whole video; panels share the width).
DEFAULT_SIZE: tuple[int, int] = (1280, 720)
#: Default camera (one of the cameras of ``models/scene.xml``: ``iso``, ``side``, ``track``).
DEFAULT_CAMERA: str = "iso"


class Quality(StrEnum):
    """Render quality.

    ``FAST`` (default): no shadows, reflections, skybox, haze, fog, textures or multisampling;
    textured materials (the checker floor) get their texture's mean colour. On Mesa llvmpipe the
    floor texture alone triples the cost of a 1280x720 frame. ``FULL``: the scene as authored
    (shadows, reflections, textures, skybox, the model's multisampling).
    """

    FAST = "fast"
    FULL = "full"


#: Geoms recoloured by the leg force, per leg (names from :mod:`rps3_mj.mj.builder`).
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


def force_colors(F: ArrayLike, f_max: float) -> NDArray[np.float32]:
    """RGBA (..., 4) of leg forces ``F`` (N) on the diverging colormap over [-f_max, f_max]."""
    u = np.clip(np.nan_to_num(np.asarray(F, dtype=float)) / f_max, -1.0, 1.0)
    rgb = np.stack([np.interp(u, _CMAP_X, _CMAP_RGB[:, c]) for c in range(3)], axis=-1)
    return np.concatenate([rgb, np.ones((*rgb.shape[:-1], 1))], axis=-1).astype(np.float32)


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


def scene_cameras(model: mujoco.MjModel | None = None) -> list[str]:
    """Camera names of the scene (default ``models/scene.xml``, loaded bare: names only)."""
    import mujoco

    from rps3_mj.mj.loader import load

    if model is None:
        from rps3_mj.mj.loader import MODEL_DIR

        path = MODEL_DIR / "scene.xml"
        if not path.is_file():
            load(path)  # raises the loader's FileNotFoundError with its explanation
        model = mujoco.MjModel.from_xml_path(os.fspath(path))
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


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
    import mujoco

    mesh = int(m.geom_dataid[g])
    if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH) and mesh >= 0:
        a, n = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
        v = np.asarray(m.mesh_vert[a : a + n], dtype=float)
        return v.max(axis=0) - v.min(axis=0)
    return 2.0 * np.asarray(m.geom_size[g], dtype=float)


def _font_scale(height: int) -> int:
    """MuJoCo's font scale (percent, ``mjtFontScale``) of the overlay for a frame height."""
    return 100 if height <= 300 else 150 if height <= 800 else 200


#: Width (px at font scale 100 %) a panel needs to hold the overlay: the widest block is the
#: bottom-left one (label column ~73 px, then "-6.62e-05 mrad", 14 characters of ~6.7 px, and
#: the margins), measured on frames of validate/bench_render.py; 5 panels of 256 px at 1280x720
#: (scale 150 %) overlap their neighbours by ~10 px.
OVERLAY_WIDTH_PX = 180
#: Characters per line of the overlay's divergence status (wrapped to stay within the panel).
STATUS_LINE_CHARS = 24


def overlay_min_width(height: int) -> int:
    """The narrowest panel (px) whose overlay does not run into the next panel, for a frame of
    ``height`` pixels (the font grows with the height)."""
    return OVERLAY_WIDTH_PX * _font_scale(height) // 100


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
    import mujoco

    for tex in range(m.ntex):
        cube = int(m.tex_type[tex]) in (
            int(mujoco.mjtTexture.mjTEXTURE_CUBE),
            int(mujoco.mjtTexture.mjTEXTURE_SKYBOX),
        )
        m.tex_width[tex] = 1
        m.tex_height[tex] = 6 if cube else 1
    m.vis.quality.shadowsize = 1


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
        model: an rps3 scene (with the mocap body :data:`~rps3_mj.mj.state.GHOST_BODY`, the leg
            geoms and the named camera); default :func:`rps3_mj.mj.loader.load` of
            ``models/scene_massless.xml``.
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
        import mujoco

        from rps3_mj.mj.index import ModelIndex
        from rps3_mj.mj.loader import load, params_from_model
        from rps3_mj.mj.state import Ghost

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
            raise ValueError(f"camera {camera!r} not in the scene; cameras: {scene_cameras(m)}")
        self._ghost = Ghost.of(m)
        ghost = self._ghost.body
        #: per ghost geom id: its drawn scale (3,) in the geom's own frame (:func:`ghost_scale`)
        self.ghost_scales: dict[int, NDArray[np.float64]] = {
            g: ghost_scale(_geom_extent(m, g)) for g in range(m.ngeom) if m.geom_bodyid[g] == ghost
        }
        self._platform_body = ModelIndex.of(m).platform  # the one named index per model
        self._leg_geoms: list[list[int]] = []
        for names in LEG_GEOMS:
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in names]
            if min(ids) < 0:
                raise ValueError(f"the scene lacks the leg geoms {names}")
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

        self._ctx, self._con, self.backend = create_context(width, height, m, _font_scale(height))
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
        self._gl_flush = gl_flush_function()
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
        with contextlib.suppress(Exception):
            self.close()

    @property
    def panels(self) -> int:
        return len(self._panels)

    def data(self, panel: int = 0) -> mujoco.MjData:
        """The ``MjData`` of a panel (its state is that of the last drawn frame)."""
        return self._panels[panel].data

    def check_poses(self, q: ArrayLike, t: ArrayLike | None = None) -> None:
        """Raise (one line, with the first bad frame) if a pose of ``q`` (n, 6) cannot be
        posed by :meth:`set_state`: the same workspace checks with this renderer's ``params``,
        done for every frame before the first is drawn (MuJoCo is never handed such a pose).

        Args:
            q: (n, 6) poses [Xc, Yc, Zc (m), phi, theta, psi (rad)].
            t: (n,) their times (s), for the message.
        """
        qa = np.asarray(q, dtype=float).reshape(-1, 6)
        ta = np.arange(qa.shape[0], dtype=float) if t is None else np.asarray(t, dtype=float)
        bad = first_bad_sample(ta, {"q": qa}, self.params)
        if bad is not None:
            raise ValueError(f"frame {bad[0]}: {bad[1]}; nothing rendered")

    # -- one frame
    def set_state(self, panel: int, q: ArrayLike, q_ref: ArrayLike, F: ArrayLike) -> None:
        """Pose the robot of ``panel`` at ``q`` (6,), the ghost at ``q_ref`` (6,), colour the legs
        by ``F`` (3,) (N), and update the panel's scene.

        ``q`` must lie on the constraint manifold (use :func:`kinematics.full_pose`).
        """
        import mujoco

        from rps3_mj.mj.state import set_state

        t0 = perf_counter()
        p = self._panels[panel]
        m, d = self.model, p.data
        self._ghost.show(d, q_ref)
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
        import mujoco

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
        import mujoco

        t0 = perf_counter()
        for p in self._panels:
            mujoco.mjr_render(p.rect, p.scene, self._con)
        t1 = perf_counter()
        if self.overlay and texts is not None:
            for i, (p, (tl1, tl2, bl1, bl2)) in enumerate(zip(self._panels, texts, strict=True)):
                self._text(mujoco.mjtGridPos.mjGRID_TOPLEFT, p.rect, tl1, tl2)
                self._text(mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, p.rect, bl1, bl2)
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
        import mujoco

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
        rectangle. Computed once per panel, drawn every frame by :meth:`_colorbar`."""
        import mujoco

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
        import mujoco

        rects, label = self._bars[panel]
        for r, red, green, blue in rects:
            mujoco.mjr_rectangle(r, red, green, blue, 1.0)
        self._text(mujoco.mjtGridPos.mjGRID_TOPRIGHT, label, f"F +{self.f_max:.0f} N")
        self._text(mujoco.mjtGridPos.mjGRID_BOTTOMRIGHT, label, f"F -{self.f_max:.0f} N")

    def _text(self, where: Any, rect: mujoco.MjrRect, left: str, right: str = "") -> None:
        """MuJoCo's overlay text (normal font) at grid position ``where`` of ``rect``."""
        import mujoco

        mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, where, rect, left, right, self._con)

    def project(self, points: ArrayLike, panel: int = 0) -> NDArray[np.float64]:
        """Pixel coordinates (..., 2) ``(column, row)`` (row 0 at the top) of world points
        (..., 3) (m) in ``panel``, with the camera of its last :meth:`set_state`."""
        import mujoco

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
        import mujoco

        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"no body named {name!r}")
        return self._panels[panel].data.xpos[bid].copy()


def overlay_texts(ep: Episode, t: float, F: ArrayLike, e: ArrayLike) -> tuple[str, str, str, str]:
    """The overlay of one panel at time ``t`` (s) with leg forces ``F`` (3,) (N) and tracking
    error ``e`` (3,) (rad, rad, m): ``(top labels, top values, bottom labels, bottom values)``,
    newline-separated; errors in mrad, mrad, mm with 3 significant figures. A run that diverged
    has a line ``status  diverged at t = ... s: <reason>`` (:attr:`Episode.divergence`) in every
    frame, so that the video cannot pass for a complete run."""
    F = np.asarray(F, dtype=float)
    e = np.asarray(e, dtype=float)
    top1 = "time\ncontroller\nscenario"
    top2 = f"{t:7.3f} s\n{ep.controller or '-'}\n{ep.scenario or '-'}"
    if ep.divergence:
        head, _, reason = ep.divergence.partition(": ")  # "diverged at t = ... s", why
        lines = textwrap.wrap(head + (":" if reason else ""), STATUS_LINE_CHARS)
        lines += textwrap.wrap(reason, STATUS_LINE_CHARS)
        top1 += "\nstatus" + "\n" * (len(lines) - 1)
        top2 += "\n" + "\n".join(lines)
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
