"""Shape-based template matching (the second paper's eq. 2), coarse to fine.

``ShapeModel.from_mask`` / ``ShapeModel.from_image`` build a template; ``model.find``
returns ``Match``es, best first; ``model.track`` searches around a previous match.
``Match.region`` is the matched area between the contours, with exact moments.
"""

from qpservo.perception.shape_match.match import Match
from qpservo.perception.shape_match.model import ShapeModel
from qpservo.perception.shape_match.pyramid import ShapeMatchError
from qpservo.perception.shape_match.refine import ellipse_axes
from qpservo.perception.shape_match.region import Region, central_moments, polygon_moments

__all__ = [
    "Match",
    "Region",
    "ShapeMatchError",
    "ShapeModel",
    "central_moments",
    "ellipse_axes",
    "polygon_moments",
]
