"""The phase machine: approach -> alignment -> insertion -> release, and their targets."""

from qpservo.phases.machine import PhaseMachine, PhaseStatus, settling_of
from qpservo.phases.settling import Settling, error_rate_px_s
from qpservo.phases.spec import PhaseError, PhaseSpec
from qpservo.phases.targets import equality_target, region_target

__all__ = [
    "PhaseError",
    "PhaseMachine",
    "PhaseSpec",
    "PhaseStatus",
    "Settling",
    "error_rate_px_s",
    "equality_target",
    "region_target",
    "settling_of",
]
