"""Semantic points measured from object masks (sub-pixel, no tracking state).

The controller aligns one 3D point of the peg with one 3D point of the hole in
both views; when their images coincide in both views the 3D points coincide. The
two points are

* ``peg_bottom_center``: the centre of the peg's bottom face (on its axis);
* ``hole_top_center``: the centre of the hole's top opening (on the fixture's top plane),

and this module measures their images from the masks alone:

* Peg: the silhouette of a vertical prism or cylinder is bounded by two straight
  side lines and, at the bottom, by the near half of the bottom face's outline.
  In an affine (weak-perspective) image the side lines touch the bottom outline
  at two antipodal points of the (centrally symmetric) bottom face, so the face
  centre is the midpoint of the two bottom silhouette corners. For a square or
  hexagonal peg those corners are sharp and found as the bottom ends of the side
  lines, refined by intersecting each side line with the adjacent bottom edge.
  For a cylinder the corners are tangent points (ill-defined along the line), so
  the bottom arc is fitted instead: in the frame (t across, s along the axis) the
  bottom ellipse is ``s = s_c + b sqrt(1 - (t / w)^2)``, linear in (s_c, b).
* Hole: the fixture's top face is red and the hole's walls and bottom are not, so
  the red mask has an inner contour, the opening's top rim. Its area centroid is
  the opening centre (affine images keep centroids); rim points next to the peg
  are treated as occluded, and a partly occluded round rim is fitted with an
  ellipse on the visible arc. A polygonal rim that is occluded gives no value.

Perspective makes both rules approximate (a fraction of a pixel at the working
distances of the tasks; ``benchmarks/perception_bench.py`` measures it).

The measurement lives in small modules: :mod:`~qpservo.perception.points` (names, the
error), :mod:`~qpservo.perception.geometry`, :mod:`~qpservo.perception.hole`,
:mod:`~qpservo.perception.peg_outline`, :mod:`~qpservo.perception.peg_polygon` and
:mod:`~qpservo.perception.peg`; this module gathers their public names.
"""

from qpservo.perception.geometry import (
    Line,
    closed_polygon_vertices,
    diagonals_intersection,
    plane_conic,
    quarter_turn,
)
from qpservo.perception.hole import HolePlane, hole_plane, hole_points, plane_homography
from qpservo.perception.peg import peg_geometry, peg_points
from qpservo.perception.peg_outline import PegGeometry
from qpservo.perception.points import (
    CONTOUR_SIGMA_PX,
    DESCRIPTIONS,
    HOLE_POINT,
    PEG_POINT,
    SemanticError,
)

__all__ = [
    "CONTOUR_SIGMA_PX",
    "DESCRIPTIONS",
    "HOLE_POINT",
    "PEG_POINT",
    "HolePlane",
    "Line",
    "PegGeometry",
    "SemanticError",
    "closed_polygon_vertices",
    "diagonals_intersection",
    "hole_plane",
    "hole_points",
    "peg_geometry",
    "peg_points",
    "plane_conic",
    "plane_homography",
    "quarter_turn",
]
