"""``render_mode="rgb_array"``: frames from MuJoCo's offscreen renderer, on the world the
environment steps (no second model).

MuJoCo needs an OpenGL context. The backend follows ``MUJOCO_GL``: ``egl`` (headless GPU or
Mesa), ``osmesa`` (software) or ``glfw`` (a display). When ``MUJOCO_GL`` is unset, they are
tried in that order; when it is ``disable`` (as in CI), or every backend fails,
:class:`RenderError` says so in one line, naming each value tried and why it failed.
"""

from __future__ import annotations

import importlib
import os

import mujoco
import numpy as np

BACKENDS = ("egl", "osmesa", "glfw")
DISABLED = ("disable", "disabled", "off", "false", "0")


class RenderError(RuntimeError):
    """No OpenGL backend could be used; the message names the ``MUJOCO_GL`` values tried."""


def gl_context_class() -> tuple[type, str]:
    """The GLContext class of the first backend that works, and its ``MUJOCO_GL`` name.

    Raises:
        RenderError: if rendering is disabled or no backend can be loaded.
    """
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env in DISABLED:
        raise RenderError(f"rendering needs an OpenGL backend, and MUJOCO_GL={env} disables it "
                          f"(tried: MUJOCO_GL={env}); set MUJOCO_GL to one of "
                          f"{', '.join(BACKENDS)}")
    tried = []
    for name in ((env,) if env else BACKENDS):
        if name not in BACKENDS:
            tried.append(f"MUJOCO_GL={name} (not one of {', '.join(BACKENDS)})")
            continue
        try:
            cls = importlib.import_module(f"mujoco.{name}").GLContext
            probe = cls(8, 8)
            probe.make_current()
            # A context that MuJoCo cannot draw with fails here, not at the first frame.
            mujoco.MjrContext(_probe_model(), mujoco.mjtFontScale.mjFONTSCALE_100.value).free()
            probe.free()
            return cls, name
        except Exception as e:  # any failure of a backend means: try the next one
            reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
            tried.append(f"MUJOCO_GL={name} ({type(e).__name__}: {reason})")
    raise RenderError("no OpenGL backend for rendering; tried " + "; ".join(tried))


def _probe_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")


class OffscreenRenderer:
    """Renders a compiled model's current state from a free camera.

    Args:
        model: The compiled MuJoCo model (its offscreen buffer is enlarged if needed).
        width: Image width, pixels.
        height: Image height, pixels.

    Raises:
        RenderError: when no OpenGL backend is available.
        ValueError: for a non-positive image size.
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480) -> None:
        if width < 1 or height < 1:
            raise ValueError(f"render size must be positive, got {width} x {height}")
        cls, self.backend = gl_context_class()
        self.model = model
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.width, self.height = width, height
        self.gl = cls(width, height)
        self.gl.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=10000)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.azimuth, self.camera.elevation = 135.0, -30.0
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.context)
        self.rect = mujoco.MjrRect(0, 0, width, height)

    def render(self, data: mujoco.MjData, lookat_W: np.ndarray, distance_m: float) -> np.ndarray:
        """An RGB frame, (height, width, 3) uint8, looking at ``lookat_W`` from ``distance_m``."""
        self.gl.make_current()
        self.camera.lookat[:] = lookat_W
        self.camera.distance = float(distance_m)
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.context)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.rect, self.context)
        return np.flipud(rgb).copy()

    def close(self) -> None:
        """Frees the GL resources (idempotent)."""
        if self.context is not None:
            self.gl.make_current()
            self.context.free()
            self.context = None
            self.gl.free()


def team_camera(p_W: np.ndarray) -> tuple[np.ndarray, float]:
    """Look-at point (the team's centroid) and a distance that frames it, for (N, 3) positions."""
    p = np.asarray(p_W, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.size == 0:
        return np.zeros(3), 5.0
    centre = p.mean(axis=0)
    spread = float(np.max(np.linalg.norm(p - centre, axis=1)))
    return centre, max(4.0, 1.6 * spread + 3.0)
