"""Visual features: image moments of a region (exact from contours, or from a mask), the
normalised moment features (x_n, y_n, a_n, alpha) with their interaction matrix, and the
feature kinds a servo stacks (points and moments)."""

from qpservo.features.kinds import (
    Feature,
    MomentFeature,
    PlaneFeature,
    PointFeature,
    plane_tilt,
    point_interaction,
    wrap_half_turn,
)
from qpservo.features.moment_features import (
    ANISOTROPY_TOL,
    FEATURE_NAMES,
    MomentFeatures,
    alpha_observable,
    anisotropy,
    moment_interaction,
)
from qpservo.features.moments import Moments, RegionError

__all__ = [
    "ANISOTROPY_TOL",
    "FEATURE_NAMES",
    "Feature",
    "MomentFeature",
    "MomentFeatures",
    "Moments",
    "PlaneFeature",
    "PointFeature",
    "RegionError",
    "alpha_observable",
    "anisotropy",
    "moment_interaction",
    "plane_tilt",
    "point_interaction",
    "wrap_half_turn",
]
