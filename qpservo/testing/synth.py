"""A tiny perspective renderer of the peg-in-hole scene drawn with cv2 (test images).

It projects the true 3D geometry with a pinhole camera and fills polygons with
sub-pixel vertices and anti-aliased edges, so tests know the exact projections of
the peg's bottom-face centre and the hole's top-opening centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

W, H = 640, 480
F_PX = 0.5 * H / np.tan(np.radians(22.5))  # fovy 45 deg


def look_at(eye, target, up=(0, 0, 1)):
    """World->camera rotation R and translation t (camera z forward, x right, y down)."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ eye


@dataclass
class Camera:
    eye: tuple
    target: tuple = (0.0, 0.0, 0.05)

    def project(self, p):
        r, t = look_at(self.eye, self.target)
        pc = np.asarray(p, float) @ r.T + t
        return np.column_stack(
            [F_PX * pc[:, 0] / pc[:, 2] + W / 2, F_PX * pc[:, 1] / pc[:, 2] + H / 2]
        )


def outline(shape: str, size: float, yaw: float, n_circle: int = 96) -> np.ndarray:
    """Cross-section outline (K, 2) in the object's plane [m]; size = diameter or side."""
    if shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, n_circle, endpoint=False)
        r = size / 2
    elif shape == "square":
        a = np.radians([45, 135, 225, 315])
        r = size / np.sqrt(2)
    elif shape == "hexagon":
        a = np.radians(np.arange(6) * 60.0)
        r = size
    else:
        raise ValueError(shape)
    a = a + yaw
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


@dataclass
class Scene:
    shape: str = "cylinder"
    peg_xy: tuple = (0.01, -0.005)
    peg_bottom_z: float = 0.12
    peg_yaw: float = 0.3
    hole_yaw: float = 0.1
    fixture_h: float = 0.045
    peg_size: float = 0.040
    hole_size: float = 0.045
    peg_len: float = 0.08
    light: float = 1.0

    def truth(self):
        return (
            np.array([*self.peg_xy, self.peg_bottom_z]),
            np.array([0.0, 0.0, self.fixture_h]),
        )


def _fill(img, pts, color):
    p = np.round(np.asarray(pts) * 16).astype(np.int32)
    cv2.fillPoly(img, [p], color, lineType=cv2.LINE_AA, shift=4)


def _hull(pts):
    return cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)


def render(scene: Scene, cam: Camera, *, noise: float = 2.0, seed: int = 0):
    """-> (rgb (H, W, 3) uint8, exact masks dict(peg, hole) bool, truth dict(peg, hole) (2,))."""
    L = scene.light
    img = (
        np.full((H, W, 3), np.array([150, 150, 140]) * L, np.float64).clip(0, 255).astype(np.uint8)
    )
    # fixture: a box 120 mm wide with the hole through its top
    box = outline("square", 0.12, scene.hole_yaw)
    top = np.column_stack([box, np.full(4, scene.fixture_h)])
    bot = np.column_stack([box, np.zeros(4)])
    body = cam.project(np.vstack([top, bot]))
    _fill(img, _hull(body), tuple(int(c * L) for c in (120, 15, 15)))
    _fill(img, cam.project(top), tuple(int(c * L) for c in (200, 25, 25)))
    rim = np.column_stack(
        [
            outline(scene.shape, scene.hole_size, scene.hole_yaw),
            np.full(len(outline(scene.shape, scene.hole_size, scene.hole_yaw)), scene.fixture_h),
        ]
    )
    _fill(img, cam.project(rim), tuple(int(c * L) for c in (40, 40, 45)))
    hole_mask = np.zeros((H, W), np.uint8)
    _fill(hole_mask, _hull(body), 255)
    _fill(hole_mask, cam.project(rim), 0)
    # peg: convex prism (the gripper block over its top part: _gripper)
    sec = outline(scene.shape, scene.peg_size, scene.peg_yaw) + np.array(scene.peg_xy)
    pb = np.column_stack([sec, np.full(len(sec), scene.peg_bottom_z)])
    pt = pb + np.array([0, 0, scene.peg_len])
    peg2d = _hull(cam.project(np.vstack([pb, pt])))
    _fill(img, peg2d, tuple(int(c * L) for c in (30, 190, 40)))
    peg_mask = np.zeros((H, W), np.uint8)
    _fill(peg_mask, peg2d, 255)
    hole_mask[peg_mask > 127] = 0
    if scene.peg_bottom_z < scene.fixture_h:
        _fixture_in_front(img, peg_mask, hole_mask, cam.project(top), cam.project(rim), body, L)
    _gripper(img, peg_mask, scene, cam, L)
    rng = np.random.default_rng(seed)
    if noise > 0:
        img = (img + rng.normal(0, noise, img.shape)).clip(0, 255).astype(np.uint8)
    pp, hp = scene.truth()
    truth = {"peg": cam.project(pp[None])[0], "hole": cam.project(hp[None])[0]}
    return img, {"peg": peg_mask > 127, "hole": hole_mask > 127}, truth


def _fixture_in_front(img, peg_mask, hole_mask, top2d, rim2d, body, L: float) -> None:
    """The peg is in the hole: the fixture outside the opening is in front of it (img,
    peg_mask and hole_mask changed in place)."""
    fix = np.zeros((H, W), np.uint8)
    _fill(fix, _hull(body), 255)
    top_m = np.zeros((H, W), np.uint8)
    _fill(top_m, top2d, 255)
    opening = np.zeros((H, W), np.uint8)
    _fill(opening, rim2d, 255)
    front = (fix > 127) & (opening <= 127) & (peg_mask > 127)
    side = front & (top_m <= 127)
    img[front & ~side] = [int(c * L) for c in (200, 25, 25)]
    img[side] = [int(c * L) for c in (120, 15, 15)]
    peg_mask[front] = 0
    hole_mask[front] = 255


def _gripper(img, peg_mask, scene: Scene, cam: Camera, L: float) -> None:
    """A grey gripper block over the peg's top part (img and peg_mask changed in place)."""
    g = np.array(scene.peg_xy)
    gz = scene.peg_bottom_z + scene.peg_len * 0.75
    grip = []
    for dx in (-0.03, 0.03):
        for dy in (-0.025, 0.025):
            for z in (gz, gz + 0.06):
                grip.append([g[0] + dx, g[1] + dy, z])
    gp = _hull(cam.project(np.array(grip)))
    _fill(img, gp, tuple(int(c * L) for c in (90, 90, 95)))
    gm = np.zeros((H, W), np.uint8)
    _fill(gm, gp, 255)
    peg_mask[gm > 127] = 0


LEFT = Camera(eye=(-0.2, -0.55, 0.5))
RIGHT = Camera(eye=(0.2, -0.55, 0.5))
