"""The servo: the nominal laws and the per-tick controller that runs them through the QP."""

from qpservo.control.goal import Goal
from qpservo.control.record import TickRecord
from qpservo.control.servo import StereoServo

__all__ = ["Goal", "StereoServo", "TickRecord"]
