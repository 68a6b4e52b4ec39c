"""Eye-in-hand task files (``mode: eye_in_hand``): servo a wrist camera onto a port.

Example (``tasks/refuel_port.yaml``)::

    mode: eye_in_hand
    name: refuel_port
    description: Bring the wrist camera 15 cm above the keyed refuelling port.
    port: {keyed: true}
    desired_distance_m: 0.15
    start: {lateral_m: 0.03, depth_m: 0.05, yaw_deg: 20, tilt_deg: 10}

Load with :meth:`EyeInHandTask.from_yaml`; :func:`task_mode` tells a stereo task file
from an eye-in-hand one. Errors are :class:`qpservo.task.spec.TaskError` (file, key
path, message), as for stereo tasks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError

from qpservo.settings.base import Section
from qpservo.settings.eye_in_hand import EyeInHandSettings
from qpservo.settings.lighting import LightingSettings
from qpservo.settings.scene import LightSettings
from qpservo.task.port import PortSpec
from qpservo.task.spec import Problem, TaskError

Vec3 = tuple[float, float, float]


class WristCameraSettings(Section):
    """The wrist camera: ideal pinhole, square pixels, centred principal point; its pose
    on the flange is the URDF frame ``frame`` (the hand-eye calibration)."""

    width: int = Field(640, gt=0, le=4096)
    height: int = Field(480, gt=0, le=4096)
    fovy_deg: float = Field(63.9, gt=0, lt=180, description="vertical field of view [deg]")
    frame: str = "wrist_camera_optical"
    depth_noise_m: float = Field(0.0, ge=0, description="Gaussian noise on the depth image")


class PanelSettings(Section):
    """The car-body panel the port sits in (a painted box, top face horizontal)."""

    centre_xy_m: tuple[float, float] = (0.12, -0.32)  # within the UR3e's reach of all starts
    size_m: tuple[float, float] = (0.60, 0.45)
    top_z_m: float = Field(0.09, gt=0)
    rgba: tuple[float, float, float, float] = (0.45, 0.05, 0.07, 1.0)
    port_region_m: tuple[float, float] = Field(
        (0.04, 0.03), description="port centre drawn in +- this around the panel centre [m]"
    )
    port_yaw_deg: float = Field(180.0, ge=0, description="port yaw drawn in +- this [deg]")


class PortSceneSettings(Section):
    panel: PanelSettings = PanelSettings()
    lights: tuple[LightSettings, ...] = (
        LightSettings(direction=(0.3, 0.4, -1.0), intensity=0.7, castshadow=False),
        LightSettings(direction=(-0.4, -0.2, -1.0), intensity=0.35, castshadow=False),
    )
    ambient: float = Field(0.25, ge=0, le=1)
    physics_hz: float = Field(500.0, gt=0)
    control_hz: float = Field(30.0, gt=0)
    accel_limit_rad_s2: float = Field(8.0, gt=0)
    render_samples: int = Field(4, ge=0)
    camera: WristCameraSettings = WristCameraSettings()
    lighting: LightingSettings = Field(
        LightingSettings(), description="lighting preset: a name, or {preset, seed}"
    )


class StartSettings(Section):
    """The start pose: the desired camera pose moved by (dx, dy) in +-lateral_m, dz in
    +-depth_m, turned by +-yaw_deg about the optical axis, tilted by +-tilt_deg about a
    random horizontal axis through the port centre."""

    lateral_m: float = Field(0.03, ge=0)
    depth_m: float = Field(0.05, ge=0)
    yaw_deg: float = Field(20.0, ge=0)
    tilt_deg: float = Field(10.0, ge=0)


class PortSuccessSettings(Section):
    lateral_mm: float = Field(0.5, gt=0)
    depth_mm: float = Field(1.0, gt=0)
    yaw_deg: float = Field(0.5, gt=0, description="checked only when yaw is observable")
    max_time_s: float = Field(10.0, gt=0, description="simulated time allowed [s]")
    dwell_s: float = Field(0.3, ge=0, description="the features' errors stay settled this long")


class SegmentationSettings(Section):
    """The classical segmenter (``qpservo.perception.port_segmentation``)."""

    backend: Literal["classical"] = "classical"
    max_saturation: float = Field(0.25, gt=0, le=1, description="steel: low saturation (HSV)")
    min_value: float = Field(0.35, ge=0, lt=1, description="steel: brighter than this (HSV)")
    min_area_px: int = Field(200, ge=1)


class MatchSettings(Section):
    """The shape template match of ``perception.features: matched``
    (``qpservo.perception.shape_match``): a cold search over the whole image at the start
    and whenever the track is lost, a tracking window after."""

    min_score: float = Field(0.7, gt=0, le=1, description="a match below is rejected (eq. 2)")
    reacquire_score: float = Field(
        0.75, gt=0, le=1, description="a tracked match below: cold search this frame"
    )
    scale_range: tuple[float, float] = Field(
        (0.6, 1.7), description="cold search: scale against the taught view (depth 10-25 cm)"
    )
    window_px: float = Field(24.0, gt=0, description="tracking: +- this around the last match")
    verify_every: int = Field(
        10,
        ge=0,
        description="every this many tracked frames, a cold search too; the better-scoring "
        "match is kept (a track locked on a wrong angle is left); 0: never",
    )
    polarity: Literal["same", "global", "any"] = "any"
    on: Literal["mask", "image"] = Field(
        "mask",
        description="match the template to the segmenter's mask (the paper's chain) or to "
        "the camera image's edges within the mask's box (the whole image when nothing "
        "is segmented)",
    )


class PortPerceptionSettings(Section):
    """The per-frame chain: ``segmenter`` (the classical ``threshold`` or the learned
    ``unet``) -> region O from the mask (``features: mask``) or from the shape template
    matched to the mask (``features: matched``) -> moment features. A frame without a
    region (port not segmented, match rejected) is counted and not used; more than
    ``max_lost_frames`` of them in a row end the episode in a safe stop."""

    segmenter: Literal["threshold", "unet"] = "threshold"
    unet_model: str | None = Field(
        None, description="segmenter unet: an .onnx path instead of the shipped port model"
    )
    features: Literal["mask", "matched"] = "mask"
    soft: bool = Field(
        True,
        description="segmenter unet, features matched: the angle from a template tracked on "
        "the network's per-pixel probability (a hard mask moves in whole pixels: the small "
        "hinge's angle sticks), position and scale from the hard mask's match "
        "(qpservo.perception.port_soft)",
    )
    angle: Literal["match", "grey"] = Field(
        "grey",
        description="features matched: grey -- the angle refined by aligning the taught "
        "view's grey patch to the frame (qpservo.perception.port_angle; the hinge's edges "
        "at sub-pixel precision, where a mask's are not); match -- the template's angle "
        "(from the probability when soft)",
    )
    exposure: Literal["fixed", "taught"] = Field(
        "taught",
        description="taught: an under-exposed frame is brightened (a camera's auto gain) so "
        "its 99th-percentile brightness is the taught view's (gain in [1, 8], applied past "
        "1.05); fixed: frames as captured",
    )
    match: MatchSettings = MatchSettings()
    max_depth_disagreement_mm: float | None = Field(
        1.0,
        gt=0,
        description="when the features settle, the depth image's distance to the port "
        "plane must agree with the taught one within this [mm] (the success bound on "
        "depth), else a safe stop (the image cannot resolve the port's edge: blur, "
        "defocus); None: no check",
    )
    max_lost_frames: int = Field(
        15, ge=0, description="consecutive frames without a region before a safe stop"
    )


class EyeInHandTask(Section):
    mode: Literal["eye_in_hand"] = "eye_in_hand"
    name: str = Field(min_length=1)
    description: str
    port: PortSpec = PortSpec()
    desired_distance_m: float = Field(0.15, gt=0, description="camera to port along its axis")
    start: StartSettings = StartSettings()
    segmentation: SegmentationSettings = SegmentationSettings()
    perception: PortPerceptionSettings = PortPerceptionSettings()
    controller: EyeInHandSettings = EyeInHandSettings()
    scene: PortSceneSettings = PortSceneSettings()
    success: PortSuccessSettings = PortSuccessSettings()

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "<dict>") -> EyeInHandTask:
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            problems = [
                Problem(
                    ".".join(str(p) for p in e.get("loc", ())),
                    str(e.get("msg", "invalid")).removeprefix("Value error, ")
                    + (
                        ""
                        if "input" not in e or isinstance(e["input"], dict)
                        else f" (got {e['input']!r})"
                    ),
                )
                for e in exc.errors(include_url=False)
            ]
            raise TaskError(source, problems) from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> EyeInHandTask:
        import yaml

        try:
            data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise TaskError(
                str(path), [Problem("", f"cannot read the file: {exc.strerror}")]
            ) from None
        except yaml.YAMLError as exc:
            raise TaskError(str(path), [Problem("", f"not valid YAML: {exc}")]) from None
        if not isinstance(data, dict):
            raise TaskError(str(path), [Problem("", "the top level must be a mapping")])
        return cls.from_dict(data, source=str(path))


def task_mode(path: str | Path) -> str:
    """``"eye_in_hand"`` or ``"stereo"`` (a file without ``mode:``), from the YAML file."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return "stereo"  # the stereo loader reports the problem with its context
    mode = data.get("mode", "stereo") if isinstance(data, dict) else "stereo"
    return str(mode)
