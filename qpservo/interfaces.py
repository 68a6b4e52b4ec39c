"""The controller's view of the world: small protocols, nothing simulation-specific.

The episode loop talks only to these. ``sim.World`` is one implementation; a real
UR3e (RTDE ``speedj``) with two real cameras would be another. Nothing in qpservo/
may assume it runs in simulation, and ground truth is never read through these.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Robot(Protocol):
    """A velocity-controlled arm with a two-state gripper."""

    @property
    def dof(self) -> int:
        """Number of actuated joints (6 for the UR3e)."""
        ...

    def joint_positions(self) -> np.ndarray:
        """Measured joint positions, shape (dof,) [rad]."""
        ...

    def joint_velocities(self) -> np.ndarray:
        """Measured joint velocities, shape (dof,) [rad/s]."""
        ...

    def command_joint_velocity(self, qd: np.ndarray) -> None:
        """Velocity reference, shape (dof,) [rad/s], tracked like UR's ``speedj``
        (joint servos with an acceleration limit) until the next command."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Close (grasp) or open (release) the gripper."""
        ...


@runtime_checkable
class StereoCamera(Protocol):
    """Two fixed, uncalibrated cameras. Images are (H, W, 3) uint8 RGB."""

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px] of both images."""
        ...

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        """The current (left, right) images, each (H, W, 3) uint8 RGB."""
        ...


@runtime_checkable
class Clock(Protocol):
    """Paces the control loop: in simulation it advances physics, on hardware it
    waits for the next camera frame."""

    @property
    def control_period_s(self) -> float:
        """Nominal control period [s] (1/30 by default)."""
        ...

    def now(self) -> float:
        """Time since the episode started [s]."""
        ...

    def tick(self) -> float:
        """Block/advance until the next control tick; return the new time [s]."""
        ...


@runtime_checkable
class RGBDCamera(Protocol):
    """One camera on the flange (eye-in-hand) giving colour and depth, e.g. a RealSense."""

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        ...

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) camera matrix K [px], as calibrated."""
        ...

    def capture_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """The current (H, W, 3) uint8 RGB image and (H, W) depth along the optical axis [m]."""
        ...
