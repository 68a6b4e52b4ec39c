"""Static rendered views of the peg hovering just above the hole's rim, for measuring the
semantic points against the world's ground truth (tests and ``benchmarks/true_sse_bench.py``).

:func:`rim_view` puts the arm (orientation held) where the alignment phase ends: the peg's
bottom-face centre ``hover_px`` above the hole point in the images, with a seeded lateral
offset of a few millimetres; the lights are scaled by ``light``. :func:`tracked_points`
measures both semantic points the way the episode's tracker re-anchors them (the hole's
rim and plane taken from the start frame, when no peg is over the opening).
Test-side knowledge (IK, ground truth); perception never sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpservo.perception.segmentation import SegmentationError, segment_object
from qpservo.perception.semantic import SemanticError
from qpservo.perception.tracking import measure_semantic, start_plane

VIEWS = ("left", "right")


@dataclass(frozen=True)
class RimView:
    """A stereo pair near the rim: images {view: (H, W, 3) uint8}, the true projections of
    the peg point and the hole point {view: (2,)} [px], and the start frame's images
    (the opening unoccluded), from which the tracker takes the rim and the plane."""

    images: dict
    start_images: dict
    peg_px: dict
    hole_px: dict


def _capture(world) -> dict:
    return dict(zip(VIEWS, world.capture(), strict=True))


def rim_view(
    world,
    *,
    hover_px: float = 30.0,
    lateral_mm: float = 3.0,
    light: float = 1.0,
    seed: int = 0,
) -> RimView:
    """Move the arm of an open ``sim.world.World`` (at its start pose) to the near-rim pose
    and render; ``lateral_mm``: radius of the seeded horizontal offset [mm]. The world's
    lights stay scaled by ``light`` (the arm stays at the new pose)."""
    rng = np.random.default_rng(seed)
    base = world.model.light_diffuse.copy()
    world.model.light_diffuse[:] = base * light
    start = _capture(world)
    q0 = world.joint_positions()
    p_tcp0, r0 = world.nominal_peg_pose(q0)
    t0 = world.truth()
    # height above the hole point that shows hover_px in the images (mean of the views)
    up = np.array([0.0, 0.0, 0.01])
    hp = t0.hole_point
    px_per_cm = np.mean([world.project(v, hp)[1] - world.project(v, hp + up)[1] for v in VIEWS])
    ang = rng.uniform(0, 2 * np.pi)
    shift = 1e-3 * lateral_mm * np.sqrt(rng.uniform()) * np.array([np.cos(ang), np.sin(ang), 0])
    goal_peg = t0.hole_point + shift + up * (hover_px / px_per_cm)
    q = world.ik(p_tcp0 + (goal_peg - t0.peg_point), r0, q0)
    world.arm.start(q)
    world.step_physics(1)
    tr = world.truth()
    return RimView(_capture(world), start, dict(tr.peg_px), dict(tr.hole_px))


def tracked_points(task, view: RimView) -> dict:
    """{view: {'peg': (2,) or None, 'hole': (2,) or None, 'hole_held': bool}}: the semantic
    points as the tracker re-anchors them (``measure_semantic`` with the start frame's rim
    and plane); a hole point the peg hides is the start frame's (``hole_held``), which
    the tracker holds."""
    out: dict = {}
    for v in VIEWS:
        rim = plane = None
        try:
            m = segment_object(view.start_images[v], "hole", task.perception)
            rim = m.inner[0] if m.inner else None
            plane = start_plane(task, view.start_images[v], rim, m.outer, mask=m.mask)
        except SegmentationError:
            pass
        out[v] = {}
        for o in ("peg", "hole"):
            try:
                out[v][o] = measure_semantic(view.images[v], o, task, plane=plane, rim=rim)
            except (SegmentationError, SemanticError):
                out[v][o] = None
        out[v]["hole_held"] = out[v]["hole"] is None
        if out[v]["hole"] is None:  # hidden by the peg: the tracker holds the start's point
            try:
                out[v]["hole"] = measure_semantic(view.start_images[v], "hole", task, plane=plane)
            except (SegmentationError, SemanticError):
                pass
    return out
