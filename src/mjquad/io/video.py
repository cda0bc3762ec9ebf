"""Videos of saved runs: MuJoCo's offscreen renderer, headless through EGL (or OSMesa, GLFW).

:func:`render_frames` yields RGB frames of a :class:`~mjquad.io.result.Result` (the scene of
:mod:`mjquad.io.render_scene`), :func:`write_video` writes them to an ``.mp4`` (imageio with
its ffmpeg plugin, the optional extra ``mjquad[video]``) or a ``.gif`` (Pillow). Frame k shows
the run at ``start_s + k * speed / fps``; a video of a span of D simulated seconds has
``round(D * fps / speed)`` frames, each captioned with the scenario, controller and time.
Cameras (:data:`CAMERAS`): ``chase`` (behind the team), ``top`` (straight down), ``orbit``
(circling the team), all following it, and ``overview`` (fixed, framing all the team flies
in the span: the smallest files).

The OpenGL context is made here from the backend classes MuJoCo ships (``mujoco.egl``,
``mujoco.osmesa``, ``mujoco.glfw``), whatever ``MUJOCO_GL`` was when ``mujoco`` was first
imported (the command line sets it to ``disable`` so that dm_control does not probe GLFW).
Which backends are tried follows the user's ``MUJOCO_GL``: unset, all of
:data:`BACKENDS` in order; one of them, only that one; ``disable`` (as CI sets it), none.
(When the command line set ``disable`` itself, it says so in :data:`DEFAULTED_ENV`, and the
value counts as unset.) When none works, :class:`NoGLError` says in one line which
``MUJOCO_GL`` values were tried.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import importlib
import math
import os
import sys
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from mjquad import validate
from mjquad.io import render_scene
from mjquad.io.figures import MissingDependencyError
from mjquad.io.render_scene import CAMERAS
from mjquad.io.result import Result
from mjquad.io.video_files import GifWriter, Mp4Writer

__all__ = ["BACKENDS", "CAMERAS", "DEFAULTED_ENV", "FORMATS", "NoGLError", "Offscreen",
           "VideoInfo", "backends_for", "frame_times", "render_frames", "write_video"]

#: OpenGL backends tried, in order, when ``MUJOCO_GL`` is unset.
BACKENDS = ("egl", "osmesa", "glfw")
#: ``MUJOCO_GL`` values that switch rendering off.
DISABLED = ("disable", "disabled", "off", "false", "0")
FORMATS = (".mp4", ".gif")
#: Set to "1" by the command line when it set ``MUJOCO_GL=disable`` itself (the user had not).
DEFAULTED_ENV = "MJQUAD_GL_DEFAULTED"
#: Longest GIF, frames (Pillow holds every frame, width x height bytes each, until it writes).
MAX_GIF_FRAMES = 1200
#: Most user geoms (trail segments, markers, ...) a frame adds.
MAX_GEOM = 20000


class NoGLError(MissingDependencyError):
    """No OpenGL backend could make a context (the message names the values tried)."""


def backends_for(environ: Mapping[str, str] = os.environ) -> tuple[str, ...]:
    """The backends to try given the environment's ``MUJOCO_GL`` (see the module docstring).

    Raises:
        NoGLError: rendering is disabled, or the value is not a backend.
    """
    value = environ.get("MUJOCO_GL", "").strip().lower()
    if value in DISABLED and environ.get(DEFAULTED_ENV) == "1":
        value = ""  # set by the command line, not by the user
    if not value:
        return BACKENDS
    if value in DISABLED:
        raise NoGLError(f"no OpenGL backend to render with: tried MUJOCO_GL={value} "
                        f"(rendering disabled; set MUJOCO_GL to one of {', '.join(BACKENDS)})")
    if value not in BACKENDS:
        raise NoGLError(f"MUJOCO_GL = {value!r}: not a rendering backend, expected one of "
                        f"{', '.join(BACKENDS)} (or unset to try them in turn)")
    return (value,)


@contextlib.contextmanager
def _muted():
    """Silences warnings and the errors that half-made GL contexts raise when collected."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda *_: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
            gc.collect()
    finally:
        sys.unraisablehook = hook


def _reason(e: BaseException) -> str:
    """The first clause of an exception's message, at most 60 characters."""
    text = (str(e).splitlines() or [""])[0].split(": ")[0].strip()
    return (text[:57] + "...") if len(text) > 60 else (text or type(e).__name__)


def _open(backend: str, model: mujoco.MjModel, width: int, height: int):
    """A current OpenGL context of ``backend`` and MuJoCo's render context on it."""
    before = os.environ.get("PYOPENGL_PLATFORM")
    gl = None
    try:
        module = importlib.import_module(f"mujoco.{backend}")
        gl = module.GLContext(width, height)
        gl.make_current()
        return gl, mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
    except BaseException:
        with contextlib.suppress(Exception):
            if gl is not None:
                gl.free()
        if before is None:
            os.environ.pop("PYOPENGL_PLATFORM", None)
        else:
            os.environ["PYOPENGL_PLATFORM"] = before
        raise


def open_gl(model: mujoco.MjModel, width: int, height: int, backends: Sequence[str]):
    """(GL context, MjrContext) of the first of ``backends`` that works.

    Raises:
        NoGLError: none did (one line, each value tried with why it failed).
    """
    why = []
    with _muted():
        for b in backends:
            try:
                return _open(b, model, width, height)
            except Exception as e:  # ImportError, OSError, GLError, mujoco.FatalError, ...
                why.append(f"{b} ({_reason(e)})")
    raise NoGLError(f"no OpenGL backend to render with: tried MUJOCO_GL={', '.join(why)}")


class Offscreen:
    """An offscreen MuJoCo renderer of ``width`` x ``height`` pixels on its own context.

    Args:
        model: The compiled model (its offscreen buffer at least that large).
        width: Frame width, pixels.
        height: Frame height, pixels.
        backends: OpenGL backends to try (see :func:`backends_for`).

    Raises:
        NoGLError: no backend of ``backends`` works.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int,
                 backends: Sequence[str]) -> None:
        self.model, self.width, self.height = model, int(width), int(height)
        self.gl, self.context = open_gl(model, self.width, self.height, backends)
        self.scene = mujoco.MjvScene(model, maxgeom=MAX_GEOM)
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)

    def render(self, data: mujoco.MjData, cam: mujoco.MjvCamera, decorate=None,
               caption: str = "") -> np.ndarray:
        """One RGB frame (height, width, 3) uint8 of ``data`` seen by ``cam``; ``decorate``
        (scene -> None) adds user geoms first; ``caption`` is written in the top-left corner."""
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        if decorate is not None:
            decorate(self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.context)
        if caption:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                               self.rect, caption, "", self.context)
        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(out, None, self.rect, self.context)
        return np.flipud(out)

    def close(self) -> None:
        """Frees the GL resources."""
        with contextlib.suppress(Exception):
            self.gl.make_current()
            self.context.free()
        with contextlib.suppress(Exception):
            self.gl.free()


def frame_times(result: Result, fps: float, *, speed: float = 1.0,
                start_s: float | None = None, end_s: float | None = None) -> np.ndarray:
    """Times shown by each frame, s: ``start + k * speed / fps`` for ``round((end - start) *
    fps / speed)`` frames (at least one); start defaults to 0, end to the run's end.

    Raises:
        ValueError: fps or speed not > 0, or an empty or inverted time span.
    """
    validate.number("--fps", fps, above=0.0)
    validate.number("--speed", speed, above=0.0)
    t_end = float(result.trajectory.t_s[-1]) if len(result.trajectory.t_s) else 0.0
    start = 0.0 if start_s is None else float(start_s)
    end = t_end if end_s is None else min(float(end_s), t_end)
    if not end > start:
        raise ValueError(f"--start = {start:g}, --end = {end:g}: the time span is empty (the "
                         f"run covers [0, {t_end:g}] s)")
    count = max(1, round((end - start) * fps / speed))
    return start + np.arange(count) * (speed / fps)


def render_frames(result: Result, *, camera: str = "chase", fps: float = 30.0,
                  width: int = 640, height: int = 480, speed: float = 1.0,
                  start_s: float | None = None, end_s: float | None = None,
                  backends: Sequence[str] | None = None) -> Iterator[np.ndarray]:
    """Yields the frames of a run, (height, width, 3) uint8 each (see :func:`frame_times`).

    Args:
        result: The run (for example from :func:`mjquad.io.result.load`).
        camera: One of :data:`CAMERAS`.
        fps: Frames per second of video.
        width: Frame width, pixels.
        height: Frame height, pixels.
        speed: Simulated seconds per second of video.
        start_s: First time shown, s (default 0).
        end_s: Last time shown, s (default the end of the run).
        backends: OpenGL backends to try; default from the environment (:func:`backends_for`).

    Raises:
        ValueError: a bad camera, size, fps, speed or time span; a run with no samples.
        NoGLError: no OpenGL backend works.
    """
    if camera not in CAMERAS:
        raise ValueError(f"--camera = {camera!r}: expected one of {', '.join(CAMERAS)}")
    validate.integer("--width", width, lo=16)
    validate.integer("--height", height, lo=16)
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ValueError(f"frame size {width}x{height}: width and height must be in "
                         f"[16, 4096] pixels")
    if len(result.trajectory.t_s) == 0:
        raise ValueError("the run has no samples to render")
    times = frame_times(result, fps, speed=speed, start_s=start_s, end_s=end_s)
    if backends is None:
        backends = backends_for()
    arena = render_scene.build(result, width, height)
    screen = Offscreen(arena.model, width, height, backends)
    fixed, title = None, f"{result.scenario} {result.controller}"
    if camera == "overview":
        fixed = render_scene.overview(result, float(times[0]), float(times[-1]), width / height,
                                      fovy_deg=float(arena.model.vis.global_.fovy))
    try:
        azimuth = None
        for t in times:
            frame = render_scene.frame_at(result, float(t))
            h = render_scene.heading_rad(result, float(t))
            target = math.degrees(h) if h is not None else (azimuth or 0.0)
            # A chase camera that turns smoothly (about a quarter of the way per frame).
            azimuth = target if azimuth is None else azimuth + 0.25 * (
                (target - azimuth + 180.0) % 360.0 - 180.0)
            render_scene.set_pose(arena, frame)
            cam = fixed or render_scene.camera(camera, result, frame, azimuth)
            yield screen.render(arena.data, cam, lambda scn, f=frame, c=cam:
                                render_scene.decorate(scn, result, f, c),
                                caption=f"{title}  t = {t:6.1f} s")
    finally:
        screen.close()


@dataclass(frozen=True)
class VideoInfo:
    """A written video: its path, frame count, the seconds spent building the scene and
    opening OpenGL (``setup_s``) and rendering and encoding the frames (``render_s``)."""

    path: Path
    frames: int
    setup_s: float
    render_s: float


def write_video(result: Result, path: str | Path, **kw) -> VideoInfo:
    """Renders a run to ``path`` (``.mp4`` or ``.gif``).

    The first frame is rendered before the file is opened, so a run that cannot be rendered
    (no OpenGL, a bad argument) leaves any existing file alone; a failure later removes the
    partial file.

    Args:
        result: The run.
        path: Output file; its suffix picks the format (:data:`FORMATS`).
        **kw: Passed to :func:`render_frames` (camera, fps, width, height, speed, start_s,
            end_s, backends).

    Raises:
        ValueError: an unknown suffix, or a bad argument of :func:`render_frames`.
        MissingDependencyError: imageio / imageio-ffmpeg (MP4) or Pillow (GIF) is missing.
        NoGLError: no OpenGL backend works.
    """
    import time

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"--out = {path}: the suffix must be one of {', '.join(FORMATS)}")
    fps = float(kw.get("fps", 30.0))
    make = Mp4Writer if suffix == ".mp4" else GifWriter
    make.check()
    if suffix == ".gif":
        count = len(frame_times(result, fps, speed=kw.get("speed", 1.0),
                                start_s=kw.get("start_s"), end_s=kw.get("end_s")))
        if count > MAX_GIF_FRAMES:
            raise ValueError(f"--out = {path}: a GIF of {count} frames; at most "
                             f"{MAX_GIF_FRAMES} (raise --speed, lower --fps, shorten "
                             f"--start/--end, or write an .mp4)")
        make = functools.partial(GifWriter, swatch=render_scene.swatch(
            result.trajectory.n_drones))
    t0 = time.perf_counter()
    frames = render_frames(result, **kw)
    try:
        first = next(frames)
        t1 = time.perf_counter()
        path.parent.mkdir(parents=True, exist_ok=True)
        writer = make(path, fps)
        try:
            writer.append(first)
            count = 1
            for frame in frames:
                writer.append(frame)
                count += 1
        except BaseException:
            writer.close(keep=False)
            path.unlink(missing_ok=True)
            raise
        writer.close()
    finally:
        frames.close()
    return VideoInfo(path, count, t1 - t0, time.perf_counter() - t1)


def render_file(run: str | Path, out: str | Path, **kw) -> str:
    """Renders the saved run ``run`` (a :func:`mjquad.io.result.save` file) to ``out``;
    returns what was done, e.g. ``"60 frames (2.0 s of video at 30 fps, chase camera,
    640x480): setup 2.1 s, 1.9 s rendering (32 frames/s)\nwrote flight.gif"``.

    Raises:
        ValueError: no such file, not a saved run, or a bad argument (see :func:`write_video`).
        MissingDependencyError: a writer's package is missing.
        NoGLError: no OpenGL backend works.
    """
    from mjquad.io import result as result_io

    run = Path(run)
    if run.is_dir():
        raise ValueError(f"{run}: is a folder, expected a saved run (runs/<name>.npz)")
    if not run.is_file():
        raise ValueError(f"{run}: no such saved run (`mjquad simulate` writes one, "
                         f"runs/<name>.npz, or --result PATH)")
    info = write_video(result_io.load(run), out, **kw)
    fps = float(kw.get("fps", 30.0))
    rate = (info.frames - 1) / info.render_s if info.frames > 1 and info.render_s > 0 else 0
    return (f"{info.frames} frames ({info.frames / fps:.1f} s of video at {fps:g} fps, "
            f"{kw.get('camera', 'chase')} camera, {kw.get('width', 640)}x"
            f"{kw.get('height', 480)}): setup {info.setup_s:.1f} s, {info.render_s:.1f} s "
            f"rendering ({rate:.0f} frames/s)\nwrote {info.path}")
