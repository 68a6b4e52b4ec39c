"""The phase machine: approach -> alignment -> insertion -> release, and their targets."""

from qpservo.phases.machine import PhaseMachine, PhaseStatus
from qpservo.phases.spec import PhaseError, PhaseSpec
from qpservo.phases.targets import equality_target, region_target

__all__ = [
    "PhaseError",
    "PhaseMachine",
    "PhaseSpec",
    "PhaseStatus",
    "equality_target",
    "region_target",
]
