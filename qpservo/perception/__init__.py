"""Perception: colour segmentation, AKAZE candidates, semantic points, tracking.

``segment`` (masks and contours per object), ``object_candidates`` (AKAZE points in
a mask), ``semantic`` (the peg's bottom-face centre and the hole's top-opening centre
measured from masks), ``tracking`` (pyramidal LK with checks, and semantic
re-anchoring), ``UNetSegmenter`` (the learned segmentation through ``cv2.dnn``;
``perception.segmenter: unet``).
"""

from qpservo.perception.candidates import format_candidates, object_candidates
from qpservo.perception.segmentation import ObjectMask, SegmentationError, iou, segment
from qpservo.perception.semantic import HOLE_POINT, PEG_POINT, SemanticError
from qpservo.perception.unet import ModelFileError, UNetSegmenter

__all__ = [
    "HOLE_POINT",
    "ModelFileError",
    "PEG_POINT",
    "ObjectMask",
    "SegmentationError",
    "SemanticError",
    "UNetSegmenter",
    "format_candidates",
    "iou",
    "object_candidates",
    "segment",
]
