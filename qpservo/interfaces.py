"""The controller's view of the world: small protocols, nothing simulation-specific.

The episode loop talks only to these. ``sim.World`` is one implementation; a real
UR3e (RTDE ``speedj``) with two real cameras would be another. Nothing in qpservo/
may assume it runs in simulation, and ground truth is never read through these:

* :class:`Robot`, :class:`StereoCamera`, :class:`Clock` -- what the loop drives and reads
  (:class:`ForceSensing`: an optional contact-force signal of the robot;
  :class:`RegionCamera`: an optional region read-out of the cameras);
* :class:`WorldBackend` -- what the runner needs to set an episode up (robot description,
  image size, a rough first guess of each camera), opened by name from the
  ``qpservo.worlds`` entry points;
* :class:`Scoring` -- optional ground truth of a simulated world (:class:`Truth`,
  :class:`SuccessReport`), read only to score a run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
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

    def stop(self, deceleration_rad_s2: float) -> None:
        """Bring every joint to rest, each decelerating at most ``deceleration_rad_s2``
        [rad/s^2] (UR's ``speedStop``/``stopj``); a later velocity command resumes motion."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Close (grasp) or open (release) the gripper."""
        ...


@runtime_checkable
class ForceSensing(Protocol):
    """Optional: a contact-force signal of the robot (the simulator's peg-fixture force,
    a UR's TCP force magnitude). The safety layer stops the arm on it."""

    def contact_force_N(self) -> float:
        """The current contact force magnitude [N]."""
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
class RegionCamera(Protocol):
    """Optional, beside :class:`StereoCamera`: a camera that can read out only a region
    of each image (a sensor's ROI read-out; the simulator renders only the region)."""

    def capture_regions(
        self, regions: Mapping[str, tuple[int, int, int, int] | None]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (left, right) images, each (H, W, 3) uint8 RGB, exact inside the view's
        box (x0, y0, x1, y1) [px: columns x0..x1-1, rows y0..y1-1] and 0 outside;
        a view whose box is None (or absent) is read whole."""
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


@dataclass(frozen=True)
class CameraGuess:
    """How rough the adaptive controller's first camera guess is (the paper's protocol for
    an uncalibrated start: the true camera perturbed in random, seeded directions)."""

    focal_error: float = 0.30  # relative focal-length error
    rotation_deg: float = 15.0  # rotation of the camera [deg]
    translation_m: float = 0.10  # displacement of the camera [m]


@runtime_checkable
class WorldBackend(Protocol):
    """What the runner needs of a world beyond the loop's protocols."""

    @property
    def urdf_path(self) -> Path:
        """The robot description the controller's kinematic model is built from."""
        ...

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px] of the images."""
        ...

    @property
    def peg_point_offset_guess(self) -> tuple[float, float, float]:
        """The controller's guess of the tracked point in the tool frame [m]."""
        ...

    def initial_camera_guess(self, *, seed: int, guess: CameraGuess) -> dict[str, np.ndarray]:
        """A rough projection matrix (3, 4) per view, the adaptive law's start."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Truth:
    """Ground truth at one instant (scoring only). Pixels: (u, v), u right, v down."""

    time_s: float
    peg_point: np.ndarray  # (3,) centre of the peg's bottom face [m]
    hole_point: np.ndarray  # (3,) centre of the hole's top opening [m]
    peg_px: dict[str, np.ndarray]  # side -> (2,)
    hole_px: dict[str, np.ndarray]  # side -> (2,)
    contact_force_N: float  # current total normal force peg <-> fixture
    insertion_depth_m: float  # rim plane to peg point along the hole axis (+ = inside)
    lateral_offset_m: float  # peg point's distance from the hole axis
    peg_tilt_rad: float  # peg axis vs the hole axis
    grasped: bool
    insertion_started: bool
    max_force_before_insertion_N: float
    protective_stop: bool = False  # the arm stopped on excessive peg-fixture force

    def as_dict(self) -> dict:
        """JSON-ready copy (arrays as lists)."""

        def conv(v):
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, dict):
                return {k: conv(x) for k, x in v.items()}
            return v

        return {k: conv(getattr(self, k)) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class SuccessReport:
    success: bool
    depth_m: float
    tilt_rad: float
    lateral_offset_m: float
    released: bool
    at_rest: bool
    collision_before_insertion: bool
    max_force_before_insertion_N: float
    max_force_N: float
    insertion_started_s: float | None
    reasons: tuple[str, ...]
    protective_stop: bool = False
    #: peak peg-fixture force from the rim crossing to the release [N] (not the floor impact)
    max_descent_force_N: float = 0.0

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["reasons"] = list(self.reasons)
        return d


@runtime_checkable
class Scoring(Protocol):
    """Optional ground-truth access of a simulated world (scoring only, never control)."""

    def truth(self) -> Truth: ...
    def true_projection(self, side: str) -> np.ndarray: ...
    def mark_insertion_started(self) -> None: ...
    def success(self, *, settle: bool = True) -> SuccessReport:
        """Score the run; ``settle=False``: as it stands now (no extra physics)."""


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
