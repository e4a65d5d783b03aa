"""The render pipeline's speed-ups change no pixel: a FAST context that skips unused uploads
draws what a full upload draws, and render_video's threaded encoder with the next frame's state
prepared during rasterization hands ffmpeg exactly the frames of a plain render loop.

ffmpeg is replaced by a recorder (``imageio_ffmpeg.write_frames`` patched) where the test is
about the bytes it receives; tests skip cleanly when no OpenGL context can be made.
"""

from __future__ import annotations

import copy
import threading

import numpy as np
import pytest
from test_render import needs_gl

from rps3_mj import Params
from rps3_mj.mj import loader
from rps3_mj.model import kinematics as kin
from rps3_mj.outputs import encoder, episodes, renderer, video

pytestmark = needs_gl

W, H = 240, 180


def _episode(n: int = 31, controller: str = "SMC") -> episodes.Episode:
    t = np.linspace(0.0, 1.0, n)
    x_ref = np.column_stack([0.1 * np.sin(6 * t), 0.1 * np.cos(6 * t), 0.5 + 0.05 * t])
    x = x_ref + 0.03 * np.exp(-3 * t)[:, None] * np.array([1.0, -1.0, 0.3])
    F = 170 + np.column_stack([150 * np.sin(6 * t + a) for a in (0.0, 2.1, 4.2)])
    p = Params()
    return episodes.Episode(
        t, kin.full_pose(x, p), kin.full_pose(x_ref, p), F, controller=controller, scenario="test"
    )


def _frame(fr: renderer.FrameRenderer, ep: episodes.Episode, k: int) -> np.ndarray:
    fr.set_state(0, ep.q[k], ep.q_ref[k], ep.F[k])
    return fr.render([renderer.overlay_texts(ep, ep.t[k], ep.F[k], ep.error[k])]).copy()


def test_fast_context_without_unused_uploads_is_pixel_identical(monkeypatch):
    ep = _episode()
    with renderer.FrameRenderer(width=W, height=H, f_max=400.0) as fr:
        shrunk = [_frame(fr, ep, k) for k in (0, 15, 30)]
        assert fr.model.vis.quality.shadowsize == 1
    with monkeypatch.context() as mp:  # the same renderer uploading every texture + shadow map
        mp.setattr(renderer, "drop_unused_gl_resources", lambda m: None)
        with renderer.FrameRenderer(width=W, height=H, f_max=400.0) as fr:
            full = [_frame(fr, ep, k) for k in (0, 15, 30)]
            assert fr.model.vis.quality.shadowsize > 1
    for a, b in zip(shrunk, full, strict=True):
        assert a.std() > 10  # a rendered scene, not a blank frame
        np.testing.assert_array_equal(a, b)


def test_the_pixel_comparison_sees_a_dropped_texture_that_is_used():
    """The comparison above can fail: with FULL quality the floor is textured, and the same
    shrinking then changes the frame."""
    ep = _episode()
    m = loader.load()
    shrunk_model = copy.deepcopy(m)
    renderer.drop_unused_gl_resources(shrunk_model)
    with renderer.FrameRenderer(m, width=W, height=H, quality="full") as fr:
        a = _frame(fr, ep, 0)
    with renderer.FrameRenderer(shrunk_model, width=W, height=H, quality="full") as fr:
        b = _frame(fr, ep, 0)
    assert np.abs(a.astype(int) - b).max() > 20


class _Recorder:
    """Stands in for ``imageio_ffmpeg.write_frames``: keeps copies of the frames it receives,
    optionally fails at frame ``fail_at``; records how it was stopped."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.frames: list[np.ndarray] = []
        self.fail_at = fail_at
        self.stopped = ""
        self.thread = ""

    def __call__(self, path, size, **kwargs):
        self.size, self.kwargs = size, kwargs

        def gen():
            self.thread = threading.current_thread().name
            try:
                while True:
                    frame = yield
                    if self.fail_at is not None and len(self.frames) == self.fail_at:
                        raise OSError("ffmpeg: No space left on device")
                    self.frames.append(np.array(frame, copy=True))
            except GeneratorExit:
                self.stopped = "closed"
                with open(path, "wb") as fh:
                    fh.write(b"fake mp4")
            except KeyboardInterrupt:
                self.stopped = "killed"
                raise

        return gen()


def test_encoder_receives_the_frames_of_a_plain_render_loop(monkeypatch, tmp_path):
    import imageio_ffmpeg

    left, right = _episode(), _episode(controller="FL")
    rec = _Recorder()
    monkeypatch.setattr(imageio_ffmpeg, "write_frames", rec)
    stats = video.render_video(
        [left, right], tmp_path / "v.mp4", fps=30.0, size=(2 * W, H), f_max=400.0
    )
    assert rec.stopped == "closed" and rec.thread != threading.current_thread().name
    assert rec.size == (2 * W, H) and stats.frames == len(rec.frames) == 31
    assert rec.kwargs["codec"] == "libx264"
    assert rec.kwargs["output_params"] == ["-crf", "23", "-preset", "veryfast"]
    # the reference: each frame posed, drawn and read before the next one is posed
    t_frames = episodes.frame_times(0.0, 1.0, 30.0)
    with renderer.FrameRenderer(width=2 * W, height=H, panels=2, f_max=400.0) as fr:
        for k in (0, 1, 17, 30):
            texts = []
            for i, ep in enumerate((left, right)):
                x = np.array([np.interp(t_frames[k], ep.t, ep.q[:, j]) for j in kin.X_INDEX])
                xr = np.array([np.interp(t_frames[k], ep.t, ep.q_ref[:, j]) for j in kin.X_INDEX])
                F = np.array([np.interp(t_frames[k], ep.t, ep.F[:, j]) for j in range(3)])
                e = np.array([np.interp(t_frames[k], ep.t, ep.error[:, j]) for j in range(3)])
                fr.set_state(i, kin.full_pose(x, fr.params), kin.full_pose(xr, fr.params), F)
                texts.append(renderer.overlay_texts(ep, float(t_frames[k]), F, e))
            np.testing.assert_array_equal(rec.frames[k], fr.render(texts), err_msg=f"frame {k}")


def test_encoder_failure_reaches_the_caller_and_leaves_no_file(monkeypatch, tmp_path):
    import imageio_ffmpeg

    rec = _Recorder(fail_at=5)
    monkeypatch.setattr(imageio_ffmpeg, "write_frames", rec)
    with pytest.raises(OSError, match="No space left"):
        video.render_video(_episode(), tmp_path / "v.mp4", size=(W, H))
    assert len(rec.frames) == 5
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name == "rps3-ffmpeg"]


def test_interrupt_kills_the_encoder_and_leaves_no_file(monkeypatch, tmp_path):
    import imageio_ffmpeg

    rec = _Recorder()
    monkeypatch.setattr(imageio_ffmpeg, "write_frames", rec)

    def progress(k: int, n: int) -> None:
        if k == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        video.render_video(_episode(), tmp_path / "v.mp4", size=(W, H), progress=progress)
    assert rec.stopped == "killed"
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name == "rps3-ffmpeg"]


def test_interrupt_that_loses_the_encoders_wake_up_still_stops(monkeypatch, tmp_path):
    """A signal can interrupt ``Condition.notify`` between waking a waiter and removing it from
    the waiter list; the stale entry then absorbs the next notification (abort's). The encoder
    must stop anyway: this hung ``rps3 render`` on SIGINT under load (found in the suite)."""
    import time

    import imageio_ffmpeg

    rec = _Recorder()
    monkeypatch.setattr(imageio_ffmpeg, "write_frames", rec)
    real_put = encoder.FrameEncoder.put
    calls = []

    def put(self, frame):
        real_put(self, frame)
        calls.append(1)
        if len(calls) == 3:
            cond = self._todo.not_empty
            t0 = time.monotonic()
            while not cond._waiters and time.monotonic() - t0 < 10:  # the thread waits
                time.sleep(0.001)
            stale = threading.Lock()
            stale.acquire()
            cond._waiters.appendleft(stale)  # what the interrupted notify leaves behind
            raise KeyboardInterrupt

    monkeypatch.setattr(encoder.FrameEncoder, "put", put)
    done = []

    def go():
        try:
            video.render_video(_episode(), tmp_path / "v.mp4", size=(W, H))
        except KeyboardInterrupt:
            done.append("interrupted")

    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(60)  # seconds: the render itself takes < 2 s; a lost wake-up hangs forever
    assert done == ["interrupted"], "render_video hung in the encoder's abort"
    assert rec.stopped == "killed"
    assert list(tmp_path.iterdir()) == []


def test_interrupt_while_the_encoder_thread_starts_stops_it(monkeypatch, tmp_path):
    """A signal that lands in ``Thread.start`` (which waits for the new thread) comes after
    the thread runs: it must not go on to start ffmpeg unattended (an interrupted ``rps3
    simulate --video`` once left a ``.part`` mp4 that ffmpeg created after the cleanup)."""
    started: list[threading.Thread] = []
    real_start = threading.Thread.start

    def start_then_interrupt(self: threading.Thread) -> None:
        real_start(self)
        started.append(self)
        raise KeyboardInterrupt

    with monkeypatch.context() as mp:
        mp.setattr(threading.Thread, "start", start_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            encoder.FrameEncoder(tmp_path / "v.mp4", (W, H), fps=30.0, crf=23, preset="veryfast")
    (thread,) = started
    thread.join(timeout=10.0)  # the poll sees an abort within 0.1 s; ffmpeg is killed
    assert not thread.is_alive()
