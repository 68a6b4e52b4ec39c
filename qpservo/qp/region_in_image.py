"""Keep an image region inside the image: a barrier row per region point and image side.

For each given point (normalised ``(x, y)`` at depth ``Z``; e.g. the region's leftmost,
rightmost, top and bottom points, which bound its box) and each image border, the pixel
distance ``h`` to the border (minus ``margin_px``) obeys ``h_dot >= -gamma h``; ``h_dot``
is linear in the camera twist through the point's interaction matrix, and in ``qd``
through ``J_cam``. Rows: ``-dh/dqd qd <= gamma h``, in pixels.
"""

from __future__ import annotations

import numpy as np

from qpservo.features.kinds import point_interaction
from qpservo.qp.camera_context import CameraTickContext
from qpservo.qp.types import Constraint, TickContext

_SIDES = ("u_min", "u_max", "v_min", "v_max")


class RegionInImage:
    slackable = True
    name = "region_fov"

    def __init__(self, *, margin_px: float, gamma: float) -> None:
        if gamma <= 0 or margin_px < 0:
            raise ValueError("region-in-image rows need gamma > 0 and margin_px >= 0")
        self.margin = float(margin_px)
        self.gamma = float(gamma)

    def rows(self, ctx: TickContext) -> Constraint | None:
        if not isinstance(ctx, CameraTickContext) or ctx.region_points.shape[0] == 0:
            return None
        K, W, H = ctx.K, *ctx.image_size
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        G, h, labels = [], [], []
        for k, ((x, y), z) in enumerate(zip(ctx.region_points, ctx.region_depths, strict=True)):
            L = point_interaction(float(x), float(y), float(z)) @ ctx.J_cam  # (2, n)
            u, v = fx * x + cx, fy * y + cy
            du, dv = fx * L[0], fy * L[1]
            # h_dot = +-du/dv . qd >= -gamma h   <=>   -+du/dv . qd <= gamma h
            for side, hk, dh in (
                ("u_min", u - self.margin, du),
                ("u_max", W - 1 - self.margin - u, -du),
                ("v_min", v - self.margin, dv),
                ("v_max", H - 1 - self.margin - v, -dv),
            ):
                G.append(-dh)
                h.append(self.gamma * hk)
                labels.append(f"{self.name}/p{k}/{side}")
        return Constraint(np.vstack(G), np.asarray(h), tuple(labels))
