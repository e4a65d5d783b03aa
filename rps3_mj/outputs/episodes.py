"""What a video shows of one simulation: its samples as an :class:`Episode`, and the frame times.

An episode is checked sample by sample before anything is rendered: every sample must be
finite, the times strictly increasing, and every pose one the renderer can draw (inside the
workspace, :func:`rps3_mj.model.kinematics.check_workspace`, and within
:data:`MAX_DRAW_DISTANCE_M` of the base). A complete run with a bad sample is refused with the
field and the first bad sample; a run that diverged is shown up to its last drawable sample and
says so (:attr:`Episode.divergence`).

Conventions (README, "Conventions"): SI units, radians, base frame XYZ (Z up), pose
``q = [Xc, Yc, Zc, phi, theta, psi]``, ``x = (phi, theta, Zc)``. Imports no mujoco.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.errors import SingularityError, WorkspaceError
from rps3_mj.inputs import shaped
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params

__all__ = [
    "DEFAULT_FPS",
    "MAX_DRAW_DISTANCE_M",
    "Episode",
    "first_bad_sample",
    "frame_times",
    "interpolate",
]

#: Default frame rate of the video (frames per video second).
DEFAULT_FPS: float = 30.0
#: Largest distance (m) of the platform centre (and the reference ghost) from the base that a
#: frame can show: the scenes are 1 m across (``<statistic extent="1.0">`` of
#: ``models/scene*.xml``) and their cameras look at that metre, so 100 m is far outside every
#: view; MuJoCo itself cannot assemble a pose much beyond 1e9 m in float64 (a loop gap of
#: eps x ``|q|`` exceeds the 1e-6 m assembly tolerance of :func:`rps3_mj.mj.state.set_state`).
MAX_DRAW_DISTANCE_M: float = 100.0


def _first(mask: NDArray[np.bool_]) -> int | None:
    return int(np.argmax(mask)) if mask.any() else None


def _when(t: NDArray[np.float64], k: int) -> str:
    return f" (t = {t[k]:.6g} s)" if k < t.shape[0] and np.isfinite(t[k]) else ""


def _bad_times(t: NDArray[np.float64]) -> tuple[int, str] | None:
    k = _first(~np.isfinite(t))
    k_inc = _first(~(np.diff(t) > 0)) if t.shape[0] > 1 else None
    if k_inc is not None and (k is None or k_inc + 1 < k) and np.isfinite(t[k_inc + 1]):
        j = k_inc + 1
        return j, (
            f"t must be strictly increasing: t[{j}] = {t[j]:.6g} s is not after "
            f"t[{j - 1}] = {t[j - 1]:.6g} s"
        )
    if k is not None:
        return k, f"t[{k}] is {t[k]} (t must be finite)"
    return None


def _undrawable(q: NDArray[np.float64], params: Params, name: str) -> tuple[int, str] | None:
    """First pose of ``q`` (n, 6) the renderer cannot draw, with why (see the module doc)."""
    far = _first(~(np.linalg.norm(q[:, :3], axis=1) <= MAX_DRAW_DISTANCE_M))
    n = q.shape[0] if far is None else far
    found = None if far is None else (far, "")
    while n > 0:  # the checks stop at the first violated condition: narrow to the first sample
        try:
            kin.check_workspace(q[:n], params, manifold_tol=1e-8)  # the tolerance of set_state
            break
        except (WorkspaceError, SingularityError) as err:
            k = int(err.index[0]) if err.index else 0
            msg = re.sub(r" at batch index \[[0-9, ]*\]", "", str(err))
            found, n = (k, msg), k
    if found is None:
        return None
    k, msg = found
    if not msg:
        dist = float(np.linalg.norm(q[k, :3]))
        msg = (
            f"the pose is {dist:.3g} m from the base, outside what a frame can show "
            f"(at most {MAX_DRAW_DISTANCE_M:g} m)"
        )
    return k, f"{name}[{k}] (pose q = {np.round(q[k], 6).tolist()}): {msg}"


def _first_nonfinite(a: NDArray[np.float64], name: str) -> tuple[int, str] | None:
    bad = _first(~np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1))
    if bad is None:
        return None
    return bad, f"{name}[{bad}] = {np.asarray(a[bad]).tolist()} is not finite"


def first_bad_sample(
    t: NDArray[np.float64],
    poses: dict[str, NDArray[np.float64]],
    params: Params | None,
    *,
    workspace: tuple[str, ...] = ("q",),
) -> tuple[int, str] | None:
    """The first sample a video cannot show, and why (one line naming the field), or None.

    Args:
        t: (n,) sample times (s).
        poses: field name -> (n, 6) poses [Xc, Yc, Zc (m), phi, theta, psi (rad)].
        params: the geometry the poses refer to (needed for ``workspace``).
        workspace: the fields whose poses must also lie in the workspace (the drawn robot; the
            ghost of the reference is drawn wherever it is, if finite and within reach).
    """
    return _earliest(t, _sample_problems(t, poses, params, workspace))


def _sample_problems(
    t: NDArray[np.float64],
    poses: dict[str, NDArray[np.float64]],
    params: Params | None,
    workspace: tuple[str, ...],
) -> list[tuple[int, str] | None]:
    found = [_bad_times(t)]
    for name, q in poses.items():
        bad = _first_nonfinite(q, name)
        found.append(bad)
        n = q.shape[0] if bad is None else bad[0]
        if name in workspace and params is not None:
            found.append(_undrawable(q[:n], params, name))
        else:
            far = _first(~(np.linalg.norm(q[:n, :3], axis=1) <= MAX_DRAW_DISTANCE_M))
            if far is not None:
                found.append((far, f"{name}[{far}] is farther than {MAX_DRAW_DISTANCE_M:g} m"))
    return found


def _earliest(
    t: NDArray[np.float64], found: list[tuple[int, str] | None]
) -> tuple[int, str] | None:
    hits = [f for f in found if f is not None]
    if not hits:
        return None
    k, why = min(hits, key=lambda f: f[0])
    return k, why if why.startswith("t") else why + _when(t, k)


def _full_poses(
    x: NDArray[np.float64], p: Params, name: str
) -> tuple[NDArray[np.float64], tuple[int, str] | None]:
    """Full poses (m, 6) of the leading samples of ``x`` (n, 3) that have one, and the first
    sample that has none (not finite, or no loop-closure solution) with why."""
    bad = _first_nonfinite(x, name)
    n = x.shape[0] if bad is None else bad[0]
    while True:
        try:
            return kin.full_pose(x[:n], p), bad
        except WorkspaceError as err:  # cos(phi) + cos(theta) <= 0 at some sample
            k = int(err.index[0]) if err.index else 0
            msg = re.sub(r" at batch index \[[0-9, ]*\]", "", str(err))
            bad, n = (k, f"{name}[{k}]: {msg}"), k


@dataclass(frozen=True)
class Episode:
    """One simulation to render, as plain arrays (the core input of the video modules).

    Attributes:
        t: (n,) sample times (s), finite and strictly increasing.
        q: (n, 6) platform pose [Xc, Yc, Zc (m), phi, theta, psi (rad)] in the base frame,
            finite and within :data:`MAX_DRAW_DISTANCE_M` of the base.
        q_ref: (n, 6) reference pose, same layout (shown as the ghost).
        F: (n, 3) leg forces (N), > 0 extends the leg.
        error: (n, 3) tracking error ``x - x_ref`` of ``x = (phi, theta, Zc)`` (rad, rad, m);
            default computed from ``q`` and ``q_ref``.
        controller: label shown in the overlay (e.g. ``"SMC"``).
        scenario: label shown in the overlay.
        divergence: ``"diverged at t = ... s: <reason>"`` for a run that diverged (shown in the
            overlay and said by ``rps3 render``); ``""`` for a complete run.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    q_ref: NDArray[np.float64]
    F: NDArray[np.float64]
    error: NDArray[np.float64] | None = None
    controller: str = ""
    scenario: str = ""
    divergence: str = ""

    def __post_init__(self) -> None:
        t = shaped(self.t, (None,), "t")
        n = t.shape[0]
        if n < 1:
            raise ValueError("t must hold at least one sample, got 0")
        q = shaped(self.q, (n, 6), "q")
        q_ref = shaped(self.q_ref, (n, 6), "q_ref")
        F = shaped(self.F, (n, 3), "F")
        # finite, increasing, within reach; the workspace needs the geometry, which only the
        # renderer knows (it checks every frame's pose before posing it)
        bad = first_bad_sample(t, {"q": q, "q_ref": q_ref}, None, workspace=())
        if bad is not None:
            raise ValueError(f"{bad[1]}; not rendered")
        if self.error is None:
            idx = list(kin.X_INDEX)
            error = q[:, idx] - q_ref[:, idx]
        else:
            error = shaped(self.error, (n, 3), "error")
        for name, value in (("t", t), ("q", q), ("q_ref", q_ref), ("F", F), ("error", error)):
            object.__setattr__(self, name, value)
        for name in ("controller", "scenario", "divergence"):
            object.__setattr__(self, name, str(getattr(self, name)))

    @classmethod
    def from_result(cls, result: Any, params: Params | None = None) -> Episode:
        """Adapt a :class:`rps3_mj.sim.results.Result` (or a dict with its field names).

        Uses ``t`` (n,), ``x`` and ``x_ref`` (n, 3) [phi, theta, Zc] (full poses via
        :func:`kinematics.full_pose`), ``F`` (n, 3), ``e`` (n, 3) and the labels
        ``metadata["controller"]``, ``metadata["scenario"]``. A run that diverged
        (``metadata["status"] == "diverged"``) is kept up to its last sample the renderer can
        draw and its :attr:`divergence` says when and why (``metadata["error"]``).

        Args:
            result: the result.
            params: geometry for the full poses; default :class:`Params` (the videos re-derive
                the poses from ``x`` with the scene's geometry anyway).

        Raises:
            ValueError: a field is missing, or a complete run holds a sample that cannot be
                shown (the message names the field and the first bad sample).
        """
        p = Params() if params is None else params
        get: Callable[[str], Any] = (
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
        meta = meta if isinstance(meta, dict) else {}
        t = shaped(get("t"), (None,), "t")
        n_all = t.shape[0]
        x = shaped(get("x"), (n_all, 3), "x")
        x_ref = shaped(get("x_ref"), (n_all, 3), "x_ref")
        F = shaped(get("F"), (n_all, 3), "F")
        e = get("e")
        e = None if e is None else shaped(e, (n_all, 3), "e")
        q, bad_x = _full_poses(x, p, "x")
        q_ref, bad_ref = _full_poses(x_ref, p, "x_ref")
        n = min(q.shape[0], q_ref.shape[0])
        poses = {"x": q[:n], "x_ref": q_ref[:n]}
        bad = _earliest(t, [bad_x, bad_ref, *_sample_problems(t[:n], poses, p, ("x",))])
        diverged = str(meta.get("status", "ok")) == "diverged"
        if bad is not None and not diverged:
            raise ValueError(
                f"{bad[1]}; the run's status is ok, so the file is damaged: nothing rendered"
            )
        n = n_all if bad is None else bad[0]
        if n == 0:
            raise ValueError(f"no sample can be shown ({bad[1] if bad else 'empty'})")
        return cls(
            t=t[:n],
            q=q[:n],
            q_ref=q_ref[:n],
            F=F[:n],
            error=None if e is None else e[:n],
            controller=_label(meta.get("controller", get("controller"))).upper(),
            scenario=_label(meta.get("scenario", get("scenario"))),
            divergence=divergence_text(meta, t, x) if diverged else "",
        )


def divergence_text(meta: dict[str, Any], t: NDArray[np.float64], x: NDArray[np.float64]) -> str:
    """``"diverged at t = ... s: <reason>"`` of a diverged run: the time is that of its last
    recorded sample ``x`` (n, 3) (where the simulation stopped), the reason the end of
    ``metadata["error"]`` (after the plant and controller in parentheses)."""
    error = str(meta.get("error") or "")
    reason = error.split("): ", 1)[1] if "): " in error else error
    finite = t[np.isfinite(t) & np.all(np.isfinite(x), axis=1)]
    when = f" at t = {float(finite[-1]):.6g} s" if finite.size else ""
    return f"diverged{when}: {reason or 'no reason recorded'}"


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


def interpolate(
    t_frames: NDArray[np.float64], t: NDArray[np.float64], a: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear interpolation of the columns of ``a`` (n, k) at ``t_frames``; held at the ends."""
    if t.shape[0] == 1:
        return np.repeat(a, t_frames.shape[0], axis=0)
    return np.stack([np.interp(t_frames, t, a[:, j]) for j in range(a.shape[1])], axis=1)
