"""The two fixed cameras of the simulated cell: rendering, segmentation, true projections.

Rendering is offscreen (``MUJOCO_GL=egl``); one renderer per image size and kind is kept,
each with an offscreen framebuffer of exactly its image size. (The model's own
``offwidth``/``offheight``, at least 800x600, would make every 640x480 render clear, shade and
resolve its 4x multisampled buffer over 1.56x the pixels, 6.25x at 320x240; the pixels of the
image's viewport are the same either way: ``tests/sim/test_render.py``.)
:meth:`Cameras.render_region` renders only a box of a view (the frames of a region read-out).
The true projection matrices are for scoring and for the calibrated baseline only; the
adaptive controller starts from :meth:`Cameras.initial_camera_guess`.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from qpservo.interfaces import CameraGuess
from qpservo.model.camera import camera_from_matrix, perturbed
from qpservo.perception.read_region import check_box
from relations.names import VIEWS
from sim.ids import SceneIds


class Cameras:
    """Renders and projects through the model's cameras ``left`` and ``right``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ids: SceneIds,
        *,
        image_size: tuple[int, int],
        shadows: bool,
    ) -> None:
        self.model, self.data, self.ids = model, data, ids
        self.size = image_size
        self.shadows = shadows
        self._renderers: dict[str, mujoco.Renderer] = {}
        self._vopt = mujoco.MjvOption()
        self._vopt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._vopt.sitegroup[:] = [0] * 6

    def _renderer(self, key: str, w: int, h: int) -> mujoco.Renderer:
        r = self._renderers.get(key)
        if r is None:
            vis = self.model.vis.global_
            size = vis.offwidth, vis.offheight
            # a renderer's framebuffer is sized from the model when it is made: exactly the
            # image (a larger buffer costs per pixel of the buffer, not of the image)
            vis.offwidth, vis.offheight = w, h
            try:
                r = mujoco.Renderer(self.model, height=h, width=w)
            finally:
                vis.offwidth, vis.offheight = size
            fl = r.scene.flags
            fl[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(self.shadows)
            fl[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            fl[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            if key.startswith("seg"):
                r.enable_segmentation_rendering()
            self._renderers[key] = r
        return r

    def camera_id(self, side: str) -> int:
        if side not in self.ids.cam:
            raise ValueError(f"camera side must be 'left' or 'right', got {side!r}")
        return self.ids.cam[side]

    def render(self, side: str) -> np.ndarray:
        """One camera's image, (H, W, 3) uint8 RGB."""
        cam = self.camera_id(side)
        r = self._renderer("rgb", *self.size)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt)
        return r.render()

    def render_region(self, side: str, box: tuple[int, int, int, int]) -> np.ndarray:
        """One camera's image (H, W, 3) uint8 RGB, rendered only inside ``box`` (x0, y0,
        x1, y1) [px] and 0 outside: the view's frustum narrowed to the box and drawn into a
        viewport of its size, so the cost is the box's pixels. Inside, the pixels are those
        of :meth:`render` up to the projection's rounding (a few pixels 1 level apart)."""
        w, h = self.size
        x0, y0, x1, y1 = check_box(box, (w, h))
        r = self._renderer("rgb", w, h)
        r.update_scene(self.data, camera=self.camera_id(side), scene_option=self._vopt)
        for k in range(2):  # both eyes of the scene's camera (mono: the same)
            _narrow_frustum(r.scene.camera[k], (w, h), (x0, y0, x1, y1))
        rect = mujoco.MjrRect(0, 0, x1 - x0, y1 - y0)
        ctx = r._gl_context  # noqa: SLF001 (mujoco.Renderer draws its whole buffer only)
        if ctx is not None:
            ctx.make_current()
        mujoco.mjr_render(rect, r.scene, r._mjr_context)  # noqa: SLF001
        crop = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
        mujoco.mjr_readPixels(crop, None, rect, r._mjr_context)  # noqa: SLF001
        out = np.zeros((h, w, 3), np.uint8)
        out[y0:y1, x0:x1] = crop[::-1]  # OpenGL's rows run bottom-up
        return out

    def render_overview(self, size: tuple[int, int] = (800, 600)) -> np.ndarray:
        r = self._renderer(f"overview{size}", *size)
        r.update_scene(self.data, camera="overview", scene_option=self._vopt)
        return r.render()

    def segmentation(self, side: str, *, supersample: int = 1) -> dict[str, np.ndarray]:
        """Per-object masks (H, W) bool from MuJoCo's segmentation rendering: ``peg``, ``hole``
        (the fixture's red parts), ``fixture`` (all of it, including the dark lining).

        supersample k renders (k H, k W) masks of the same view: pixel (i, j) there covers
        ((i + 0.5) / k - 0.5, (j + 0.5) / k - 0.5) in image pixels (for sub-pixel truth)."""
        cam = self.camera_id(side)
        if not isinstance(supersample, int) or not 1 <= supersample <= 8:
            raise ValueError(f"supersample must be an integer in 1..8, got {supersample!r}")
        w, h = self.size
        r = self._renderer(f"seg{supersample}", supersample * w, supersample * h)
        r.update_scene(self.data, camera=cam, scene_option=self._vopt)
        seg = r.render()
        ids, types = seg[..., 0], seg[..., 1]
        geom = types == int(mujoco.mjtObj.mjOBJ_GEOM)
        return {
            "peg": geom & np.isin(ids, list(self.ids.peg_geoms)),
            "hole": geom & np.isin(ids, list(self.ids.red_geoms)),
            "fixture": geom & np.isin(ids, list(self.ids.fixture_geoms)),
            "marker": geom & (ids == self.ids.marker_geom),
        }

    def true_projection(self, side: str) -> np.ndarray:
        """The true 3x4 pixel projection M of a camera: [u, v, 1] ~ M @ [p; 1], p in the base
        frame [m], (u, v) in pixels with pixel (row v, column u) centred on integers."""
        cid = self.camera_id(side)
        m, d = self.model, self.data
        w, h = self.size
        f = 0.5 * h / math.tan(math.radians(m.cam_fovy[cid]) / 2)
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        mujoco.mj_kinematics(m, d)  # camera poses follow model edits immediately
        Rwc = d.cam_xmat[cid].reshape(3, 3)  # columns: cam x (right), y (up), z (back)
        Rcw = np.diag([1.0, -1.0, -1.0]) @ Rwc.T  # to x right, y down, z forward
        t = -Rcw @ d.cam_xpos[cid]
        return K @ np.hstack([Rcw, t[:, None]])

    def project(self, side: str, p: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of a base-frame point through the true camera, shape (2,)."""
        y = self.true_projection(side) @ np.r_[p, 1.0]
        return y[:2] / y[2]

    def initial_camera_guess(self, *, seed: int, guess: CameraGuess) -> dict[str, np.ndarray]:
        """The adaptive law's start: each true camera perturbed in seeded random directions
        by ``guess`` (focal error, rotation, translation), the paper's uncalibrated start."""
        w, h = self.size
        out = {}
        for k, side in enumerate(VIEWS):
            cam = camera_from_matrix(self.true_projection(side), w, h)
            rough = perturbed(
                cam,
                seed=seed * 2 + k,
                focal_error=guess.focal_error,
                rotation_deg=guess.rotation_deg,
                translation_m=guess.translation_m,
            )
            out[side] = rough.M
        return out

    def move(self, side: str, *, pan_rad: float = 0.0, shift_m=(0.0, 0.0, 0.0)) -> None:
        """Bump a camera (fault injection): pan it by ``pan_rad`` about the vertical through
        its centre and shift it by ``shift_m`` (3,) [m] in the base frame."""
        cid = self.camera_id(side)
        m = self.model
        qz = np.array([math.cos(pan_rad / 2), 0.0, 0.0, math.sin(pan_rad / 2)])
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, qz, m.cam_quat[cid].copy())
        m.cam_quat[cid] = q
        m.cam_pos[cid] = m.cam_pos[cid] + np.asarray(shift_m, float)
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_comPos(m, self.data)
        mujoco.mj_camlight(m, self.data)  # camera poses now, not at the next step

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


def _narrow_frustum(cam: Any, size: tuple[int, int], box: tuple[int, int, int, int]) -> None:
    """Narrow an ``mjvGLCamera``'s frustum from the whole ``size`` (W, H) image to ``box``
    (x0, y0, x1, y1) [px, rows top-down]. MuJoCo's frustum: horizontally centre +- width
    (width 0: +- half the height times the viewport's aspect), vertically bottom..top."""
    w, h = size
    x0, y0, x1, y1 = box
    top, bottom = cam.frustum_top, cam.frustum_bottom
    half_w = cam.frustum_width or 0.5 * (w / h) * (top - bottom)
    left, sx, sy = cam.frustum_center - half_w, 2 * half_w / w, (top - bottom) / h
    cam.frustum_center = left + 0.5 * (x0 + x1) * sx
    cam.frustum_width = 0.5 * (x1 - x0) * sx
    cam.frustum_top, cam.frustum_bottom = top - y0 * sy, top - y1 * sy
