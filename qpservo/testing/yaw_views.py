"""Ground truth of the peg's yaw relative to the opening, and static rendered views with a
chosen yaw error, for testing the image yaw (``qpservo.perception.yaw``) and for the
episodes' yaw diagnostics. Test-side knowledge (the sim's bodies); perception never sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpservo.perception.segmentation import SegmentationError, segment_object
from qpservo.perception.semantic import SemanticError
from qpservo.perception.tracking import measure_semantic, start_plane
from qpservo.perception.yaw import ViewYaw, symmetry_period_rad, view_yaw, wrap_period

VIEWS = ("left", "right")


def true_relative_yaw(world, shape: str) -> float:
    """The peg's yaw about the world's up axis relative to the fixture's [rad], wrapped
    into the shape's symmetry period (both bodies' flats face their own +-x axis)."""
    period = symmetry_period_rad(shape)
    if period is None:
        raise ValueError(f"a {shape!r} peg has no yaw")
    R = world.data.xmat[world.ids.peg_body].reshape(3, 3)
    return wrap_period(math.atan2(R[1, 0], R[0, 0]) - world.hole_yaw, period)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class YawView:
    """A stereo pair with the peg ``height_mm`` above the hole point, turned by ``turn_rad``
    about the world's up axis from the start orientation; ``true_yaw_rad`` its yaw
    relative to the opening; ``start_images`` the opening unoccluded."""

    images: dict
    start_images: dict
    turn_rad: float
    true_yaw_rad: float


def yaw_view(world, shape: str, *, turn_rad: float, height_mm: float = 8.0, lateral_mm=(0, 0)):
    """Move the arm of an open ``sim.world.World`` (at its start pose) so the peg point is
    ``height_mm`` above the hole point (+ ``lateral_mm`` (2,) horizontally), turned by
    ``turn_rad`` about the vertical through the peg point, and render."""
    start = dict(zip(VIEWS, world.capture(), strict=True))
    q0 = world.joint_positions()
    p_tcp0, r0 = world.nominal_peg_pose(q0)
    t0 = world.truth()
    goal = t0.hole_point + 1e-3 * np.array([lateral_mm[0], lateral_mm[1], height_mm])
    Rz = _rot_z(turn_rad)
    # the peg point turns about itself: the tcp moves by Rz about it
    tcp = goal + Rz @ (p_tcp0 - t0.peg_point)
    q = world.ik(tcp, Rz @ r0, q0)
    world.arm.start(q)
    world.step_physics(1)
    images = dict(zip(VIEWS, world.capture(), strict=True))
    return YawView(images, start, turn_rad, true_relative_yaw(world, shape))


def measured_view_yaws(task, view: YawView) -> dict[str, ViewYaw | None]:
    """{view: ViewYaw or None}: the peg's face fit (``measure_semantic``, the start frame's
    rim and plane, as the tracker does) turned into the view's relative yaw."""
    out: dict[str, ViewYaw | None] = {}
    for v in VIEWS:
        out[v] = None
        try:
            m = segment_object(view.start_images[v], "hole", task.perception)
            rim = m.inner[0] if m.inner else None
            plane = start_plane(task, view.start_images[v], rim, m.outer, mask=m.mask)
            memo: dict = {}
            measure_semantic(view.images[v], "peg", task, plane=plane, rim=rim, memo=memo)
        except (SegmentationError, SemanticError):
            continue
        face = memo.get("face")
        if plane is not None and plane.homography is not None and face is not None:
            out[v] = view_yaw(face, plane.homography, task.peg.shape)
    return out
