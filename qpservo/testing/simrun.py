"""A scripted 'servo run' in the simulated world for perception tests and benchmarks.

The tool moves with its orientation held (as the controller does) along a smooth
path from the start pose to 3 cm above the hole, commanded as joint velocities
through the world's IK helpers (test-side knowledge; perception never sees them).
Each frame yields the stereo images, the exact segmentation masks (when asked) and
the ground truth.
"""

from __future__ import annotations

import numpy as np

from qpservo.perception.segmentation import boundary_contours
from qpservo.perception.semantic import SemanticError, hole_plane, hole_points, peg_points

VIEWS = ("left", "right")


def servo_frames(
    world, seconds: float, *, hover_m: float = 0.03, seg_every: int = 0, supersample: int = 1
):
    """Yield (k, images, segs or None, truth) for ``seconds`` at the control rate; segs
    (every ``seg_every`` frames) are rendered ``supersample`` times finer."""
    dt = world.control_period_s
    q = world.joint_positions()
    p_tcp0, r0 = world.nominal_peg_pose(q)
    t0 = world.truth()
    goal = p_tcp0 + (t0.hole_point + np.array([0, 0, hover_m]) - t0.peg_point)
    n = int(round(seconds / dt))
    for k in range(1, n + 1):
        s = min(1.0, k * dt / (0.8 * seconds))
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk profile
        target = p_tcp0 + blend * (goal - p_tcp0)
        q_next = world.ik(target, r0, q)
        world.command_joint_velocity((q_next - world.joint_positions()) / dt)
        world.tick()
        q = q_next
        images = dict(zip(VIEWS, world.capture(), strict=True))
        segs = None
        if seg_every and k % seg_every == 0:
            segs = {v: world.segmentation(v, supersample=supersample) for v in VIEWS}
        yield k, images, segs, world.truth()


def exact_planes(task, seg, *, supersample: int = 1) -> dict:
    """The hole plane of each view from an exact segmentation render (the hole unoccluded)."""
    out = {}
    for v in VIEWS:
        outer, inner = boundary_contours(seg[v]["hole"], supersample=supersample)
        peg = _coarse(seg[v]["peg"], supersample)
        out[v] = hole_plane(inner[0], task.hole.shape, outer=outer, occluder=peg)
    return out


def _coarse(mask, supersample: int):
    """A fine (supersampled) bool mask at image resolution (any fine pixel set)."""
    if supersample == 1:
        return mask
    h, w = mask.shape[0] // supersample, mask.shape[1] // supersample
    fine = mask[: h * supersample, : w * supersample]
    return fine.reshape(h, supersample, w, supersample).any(axis=(1, 3))


def exact_semantic(task, seg, size, *, supersample: int = 1, planes=None) -> dict:
    """{view: {'peg': (2,), 'hole': (2,) or None}}: the semantic points on an exact segmentation
    render ``seg`` ({view: masks}, rendered ``supersample`` times finer) by the functions
    perception uses, from the masks' sub-pixel edges. The hole plane is ``planes`` (the
    hole is static: pass the first frame's) or this render's."""
    out = {}
    for v in VIEWS:
        outer, _ = boundary_contours(seg[v]["peg"], supersample=supersample)
        hole_outer, inner = boundary_contours(
            seg[v]["hole"] | seg[v]["peg"], supersample=supersample
        )
        if planes:
            q = planes[v]
        else:
            peg = _coarse(seg[v]["peg"], supersample)
            q = hole_plane(inner[0], task.hole.shape, outer=hole_outer, occluder=peg)
        try:  # (not measurable while the peg hides part of a polygonal rim)
            hole = hole_points(inner, task.hole.shape, horizon=q.horizon)["hole_top_center"]
        except SemanticError:
            hole = None
        out[v] = {
            "peg": peg_points(outer, task.peg.shape, plane=q, image_size=size)["peg_bottom_center"],
            "hole": hole,
        }
    return out
