"""The semantic points the controller aligns, their descriptions, and the error raised when
one cannot be measured. See :mod:`qpservo.perception.semantic` for how they are measured."""

from __future__ import annotations

from qpservo.errors import QPServoError

PEG_POINT = "peg_bottom_center"


HOLE_POINT = "hole_top_center"
CONTOUR_SIGMA_PX = 0.35  # noise of a binary mask's contour [px]
DESCRIPTIONS = {
    "peg_bottom_center": "centre of the peg's bottom face, on the peg's axis",
    "peg_bottom_left": "left bottom corner of the peg's silhouette (side meets bottom edge)",
    "peg_bottom_right": "right bottom corner of the peg's silhouette (side meets bottom edge)",
    "peg_lowest": "lowest point of the peg's bottom edge, on the axis",
    "peg_axis_top": "top of the visible part of the peg's axis",
    "hole_top_center": "centre of the hole's top opening, on the fixture's top plane",
    "hole_far_rim": "far rim of the hole (topmost point of the opening in the image)",
    "hole_near_rim": "near rim of the hole (lowest point of the opening in the image)",
    "hole_left_rim": "left rim of the hole (leftmost point of the opening)",
    "hole_right_rim": "right rim of the hole (rightmost point of the opening)",
}


class SemanticError(QPServoError, ValueError):
    """A semantic point cannot be measured from this mask (what and why)."""
