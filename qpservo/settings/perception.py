"""Perception and selector settings. Read by perception and the selectors.

HSV ranges are in OpenCV units: H in [0, 180) (degrees / 2), S and V in [0, 255].
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from qpservo.settings.base import Section

HsvRange = tuple[tuple[int, int, int], tuple[int, int, int]]


class PerceptionSettings(Section):
    # paper: green hue 60-120 deg -> 30-60 in OpenCV units (widened for shading)
    peg_hsv: list[HsvRange] = Field(default_factory=lambda: [((30, 80, 30), (90, 255, 255))])
    # paper: red hue 0-10 or 170-180 (two bands around the wrap-around)
    hole_hsv: list[HsvRange] = Field(
        default_factory=lambda: [((0, 100, 30), (10, 255, 255)), ((170, 100, 30), (180, 255, 255))]
    )
    tracking: Literal["lk", "reanchor"] = "reanchor"
    segmenter: Literal["hsv", "unet"] = Field(
        "hsv",
        description="hsv: the colour thresholds below; unet: the learned segmentation "
        "(qpservo.perception.unet, the shipped stereo model unless unet_model is set)",
    )
    unet_model: str | None = Field(
        None, description="segmenter unet: an .onnx path instead of the shipped stereo model"
    )
    # segmentation clean-up
    morph_kernel_px: int = Field(3, ge=1, description="opening/closing kernel size [px]")
    min_area_px: int = Field(200, ge=1, description="smallest accepted object area [px^2]")
    subpixel_contours: bool = Field(
        True,
        description="refine mask contours to the anti-aliased edge (sub-pixel coverage, "
        "unmixed from the colours inside and outside); off: the binary mask's edge",
    )
    # AKAZE candidates
    akaze_threshold: float = Field(1e-4, gt=0, description="AKAZE detector response threshold")
    mask_dilate_px: int = Field(4, ge=0, description="candidates may lie this far outside the mask")
    dedup_px: float = Field(2.0, ge=0, description="candidates closer than this are merged [px]")
    max_candidates: int = Field(60, ge=1, description="per object and view, strongest first")
    # Lucas-Kanade tracking
    lk_win_px: int = Field(21, ge=5, description="LK window size [px]")
    lk_levels: int = Field(3, ge=0, description="LK pyramid levels above the base image")
    lk_fb_max_px: float = Field(1.0, gt=0, description="forward-backward error bound [px]")
    lk_residual_max: float = Field(20.0, gt=0, description="mean abs patch residual bound [grey]")
    read_regions: bool = Field(
        True,
        description="read out only the image regions the tracker reads (LK's reach, the "
        "measurement windows), when the camera can: the simulator renders only them; the "
        "tracker's outputs are the same as on whole frames",
    )
    read_region_motion_px: float = Field(
        16.0,
        gt=0,
        description="how far a tracked point may move between frames inside a read region "
        "[px]; a point that moved more than half of it gets whole frames",
    )
    # semantic points / re-anchoring
    occlusion_margin_px: int = Field(
        3, ge=0, description="rim points this close to the other object count as occluded [px]"
    )
    reanchor_gain: float = Field(
        1.0,
        gt=0,
        le=1,
        description="weight of the re-measured point against the LK-propagated one "
        "(1: pure re-anchoring; lower: smoother, the LK motion carries the rest)",
    )
    reanchor_max_jump_px: float = Field(
        25.0, gt=0, description="a re-anchored point moving farther per frame is a loss [px]"
    )


class SelectorSettings(Section):
    backend: Literal["geometric", "llm", "replay"] = "geometric"
    fallback: Literal["geometric", "fail"] = "geometric"
    retries: int = Field(2, ge=0, description="llm: asks again this often per prompt")
    timeout_s: float = Field(60.0, gt=0, description="llm: wait for one reply at most [s]")
    health_timeout_s: float = Field(
        5.0,
        gt=0,
        description="llm: the endpoint's models list must answer within this before the "
        "first prompt, else the fallback starts at once [s]",
    )
    all_or_nothing: bool = Field(
        False,
        description="llm: one failed prompt makes the whole selection fall back (default: "
        "only that part comes from the geometric selector)",
    )
    structured: Literal["auto", "on", "off"] = Field(
        "auto",
        description="llm: ask for JSON-schema structured output (auto: until the server "
        "refuses it)",
    )
    images: bool = Field(
        False,
        description="llm: send both views as images with the points drawn and numbered "
        "(for vision models); off: text only, as in the paper",
    )
    image_max_px: int = Field(
        512, ge=64, le=4096, description="llm images: longest side after downscaling [px]"
    )
    image_crop: bool = Field(
        True,
        description="llm images: show the region around the listed points (legible numbers) "
        "rather than the whole view",
    )
    base_url: str | None = None
    model: str | None = None
    api_key: str | None = Field(
        None, description="prefer env QPSERVO_LLM_API_KEY; never commit a key to a task file"
    )
    temperature: float = Field(0.0, ge=0, le=2)
    max_tokens: int = Field(1500, gt=0)
    transcript: str | None = Field(None, description="replay backend: path of a JSON transcript")
    record: str | None = Field(None, description="llm backend: write a JSON transcript here")
    snap_px: float = Field(
        4.0, ge=0, description="a returned point must lie this close to a candidate [px]"
    )
    semantic_snap_px: float = Field(
        6.0, ge=0, description="the chosen point snaps to its semantic point within this [px]"
    )
    prompts_dir: str | None = Field(None, description="prompt templates (default: prompts/)")
