"""Sub-pixel boundaries for the learned masks: the network says which object a pixel
belongs to, the image says where in the boundary band the edge lies.

The U-Net runs at a fraction of the frame's resolution (160x120 for a 640x480 frame: one
network pixel is 4x4 image pixels), so its upsampled masks are right to about half a
network pixel. Around each mask's boundary, in a band ``band_px`` wide on either side,
each pixel's colour ``c`` is unmixed between the local object colour ``f`` (mean of the
mask's pixels deeper than the band, in a ``window_px`` box) and the local background
colour ``b`` (mean of the pixels farther out than the band): the covered fraction is
``alpha = ((c - b) . (f - b)) / |f - b|^2``, clipped to [0, 1] (a blurred or
anti-aliased edge is a linear blend of the two). Where ``f`` and ``b`` are closer than
``min_contrast`` grey levels, or one of them has no pixels in the box, the network's
mask is kept. The refined mask is ``alpha >= 0.5``; a pixel claimed by two objects goes to
the one covering more of it. The same unmixing as ``port_segmentation.coverage`` (the
classical port segmenter's soft mask), restricted to a box around the object for speed.

``chroma``: unmix the pixels' chromaticity (colour over brightness, ``chromaticity``)
instead of their colour. The faces of a polyhedral peg differ in brightness, not in
chromaticity, and the network's commonest error (a network pixel of dark grey finger or
table labelled peg) differs from the peg in chromaticity by far more than in grey
level. ``inner_band_px`` (default ``band_px``) reaches that far inside the mask, where
those pixels are. A blend's chromaticity weighs each colour by its brightness
(``c = a F + (1 - a) B`` has the chromaticity blend ``b = a S_F / (a S_F + (1 - a)
S_B)``, and the denominator is the pixel's own brightness); ``by_area`` maps the
unmixed fraction back to the covered area, ``a = b S / S_F``, with the brightness of the
object pixels nearest to each band pixel (not a window's mix of faces and backgrounds;
``area_fraction``, ``nearest_mean``). ``max_residual``: a band
pixel that is no blend of the two local colours (far off the line through them, by more
than the image's noise there: ``noise_sigma``) is a third colour and not the object's.
"""

from __future__ import annotations

from collections.abc import Collection

import cv2
import numpy as np
from scipy import ndimage

KERNEL = np.ones((3, 3), np.uint8)
#: brightness floor of ``chromaticity`` (R + G + B, grey levels): darker pixels count as
#: dark grey (their chromaticity is noise)
DARK_SUM = 30.0
#: the third-colour test's noise allowance: a band pixel is a third colour only if its
#: distance off the object-background line exceeds ``max_residual |f - b|`` and this many
#: standard deviations of the image's noise there (``noise_sigma``, in chromaticity
#: units for the pixel's brightness: dark, noisy frames)
THIRD_NOISE_SIGMAS = 3.0
#: ``by_area``'s brightnesses: the mean over the side's pixels within this radius [px]
#: (a (2 r + 1)^2 box) of the band pixel's nearest pixel on that side (``nearest_mean``)
LOCAL_RADIUS_PX = 1
#: ``area_fraction``'s highlight test: a band pixel is brighter than every background pixel
#: near it (so its brightness is the object's) only by more than this fraction of the
#: brightest one; less is the shading and rounding of one background (a floor pixel one
#: grey level brighter than its neighbours is floor)
HIGHLIGHT_MARGIN = 0.05
NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def chromaticity(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32: each pixel's RGB over its brightness (R + G + B, at least
    ``DARK_SUM``), x 300 so that a grey pixel is (100, 100, 100) and the contrast
    threshold is in comparable units."""
    img = np.asarray(image, np.float32)
    return img * (300.0 / np.maximum(img.sum(axis=2, keepdims=True), DARK_SUM))


def noise_sigma(image: np.ndarray) -> float:
    """The image's sensor noise [grey levels, per channel], robust to edges: per channel
    the median absolute response to the 3x3 kernel [[1,-2,1],[-2,4,-2],[1,-2,1]] (which
    cancels any linear ramp; its response to white noise of deviation s has deviation
    6 s) over 0.6745 x 6 (Immerkaer's estimator, with a median for the mean), averaged
    over the channels. image: (H, W) or (H, W, C)."""
    img = np.asarray(image, np.float32)
    if min(img.shape[:2]) < 3:
        return 0.0
    channels = img.shape[2] if img.ndim == 3 else 1
    resp = cv2.filter2D(img, -1, NOISE_KERNEL)[1:-1, 1:-1].reshape(-1, channels)
    return float(np.median(np.abs(resp), axis=0).mean()) / (0.6745 * 6.0)


def area_fraction(
    beta: np.ndarray, s_f: np.ndarray, bright: np.ndarray, s_b_max: np.ndarray
) -> np.ndarray:
    """Covered area fraction (m,) of band pixels whose chromaticity is the blend ``beta``
    (m,) of the object's and the background's, with the object's brightness ``s_f`` there,
    the pixel's own brightness ``bright`` and the brightest background nearby ``s_b_max``
    (m,) [R + G + B].

    A blend ``c = a F + (1 - a) B`` has brightness ``S = a s_f + (1 - a) S_B`` and
    chromaticity ``beta = a s_f / S``, so ``a = beta S / s_f`` whatever the background's
    brightness ``S_B`` (a dark gap inside the band, a finger of another grey). The
    background that blend implies, ``S_B = S (1 - beta) / (1 - a)``, is no brighter than
    ``s_b_max``: ``a <= 1 - S (1 - beta) / s_b_max`` (a floor pixel beside a background of
    mixed colours is not object however its chromaticity projects), where the pixel is no
    brighter than ``s_b_max`` itself, within ``HIGHLIGHT_MARGIN`` (brighter than every
    background pixel near it by more, its brightness is the object's: a highlight). The
    fraction is never lowered below ``beta``: a pixel darker than the object's nearest
    pixels is as likely the object's shading falling toward its silhouette as a blend with
    a darker background."""
    area = beta * bright / np.maximum(s_f, 1e-6)
    cap = np.where(
        bright <= s_b_max * (1.0 + HIGHLIGHT_MARGIN),
        1.0 - (1.0 - beta) * bright / np.maximum(s_b_max, 1e-6),
        np.inf,
    )
    return np.clip(np.maximum(beta, np.minimum(area, cap)), 0.0, 1.0)


def nearest_mean(
    values: np.ndarray, side: np.ndarray, at: np.ndarray, *, radius_px: int = LOCAL_RADIUS_PX
) -> np.ndarray:
    """(m,): at each pixel of ``at`` ((h, w) bool, m of them), the mean of ``values``
    ((h, w)) over the pixels of ``side`` ((h, w) bool) within ``radius_px`` (a box) of the
    pixel's nearest ``side`` pixel (exact Euclidean distance transform): the brightness of
    the face or background the pixel's own edge meets, along its normal, not a window's
    mix of faces and backgrounds. NaN where ``side`` is empty."""
    if not side.any():
        return np.full(np.count_nonzero(at), np.nan, np.float32)
    near = ndimage.distance_transform_edt(~side, return_distances=False, return_indices=True)
    k = (2 * radius_px + 1,) * 2
    weight = side.astype(np.float32)
    num = cv2.boxFilter(values.astype(np.float32) * weight, -1, k, normalize=False)
    den = cv2.boxFilter(weight, -1, k, normalize=False)
    ys, xs = near[0][at], near[1][at]
    return num[ys, xs] / den[ys, xs]


def band_area(
    beta: np.ndarray,
    bright: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    band: np.ndarray,
    *,
    window_px: int,
) -> np.ndarray:
    """``area_fraction`` of the band's pixels (``band`` (h, w) bool, m of them; ``beta``
    (m,) their chromaticity fractions; ``bright`` (h, w) brightness) with the object's
    brightness of the nearest object pixels (``nearest_mean`` over ``inner``) and the
    brightest background pixel (``outer``) in the ``window_px`` box."""
    s_f = nearest_mean(bright, inner, band)
    s_b_max = cv2.dilate(bright * outer, np.ones((window_px, window_px), np.uint8))[band]
    return area_fraction(beta, s_f, bright[band], s_b_max)


def third_colour(
    res: np.ndarray, dd: np.ndarray, max_residual: float, noise: np.ndarray | float
) -> np.ndarray:
    """(m,) bool: band pixels whose residual ``res`` (m, 3) off the object-background line
    exceeds ``max_residual |f - b|`` (``dd`` (m,) = ``|f - b|^2``) and
    ``THIRD_NOISE_SIGMAS`` standard deviations of the noise (``noise`` per channel, in the
    residual's units)."""
    floor = max_residual**2 * dd + 3.0 * (THIRD_NOISE_SIGMAS * np.asarray(noise)) ** 2
    return np.einsum("ij,ij->i", res, res) > floor


def _box(ys: np.ndarray, xs: np.ndarray, shape: tuple[int, ...], pad: int) -> tuple[slice, slice]:
    """The (rows, cols) slices of the pixels ``ys, xs`` grown by ``pad``, inside ``shape``."""
    h, w = shape[:2]
    rows = slice(max(int(ys.min()) - pad, 0), min(int(ys.max()) + pad + 1, h))
    return rows, slice(max(int(xs.min()) - pad, 0), min(int(xs.max()) + pad + 1, w))


def _unmix(
    img: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    band: np.ndarray,
    window_px: int,
    min_contrast: float,
) -> tuple[np.ndarray, ...]:
    """``object_coverage``'s unmixing of the band's pixels (``band`` (h, w) bool, m of them)
    of ``img`` (h, w, k) between the mean colours ``f`` of the object's pixels (``inner``,
    (h, w) float 0/1) and ``b`` of the background's (``outer``) in a ``window_px`` box:
    (alpha (m,) clipped to [0, 1], d = f - b (m, k), |d|^2 (m,), b (m, k), ok (m,): both
    sides present and ``|d|`` over ``min_contrast``)."""
    size = (window_px, window_px)

    def local_mean(values: np.ndarray, weight: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Mean of ``values`` ((h, w) or (h, w, k)) over the window's pixels of ``weight``
        ((h, w), ``n`` of them) at the band's pixels: (m,) or (m, k)."""
        if values.ndim == 3:
            weight, n = weight[..., None], n[:, None]
        return cv2.boxFilter(values * weight, -1, size, normalize=False)[band] / np.maximum(n, 1e-6)

    nf = cv2.boxFilter(inner, -1, size, normalize=False)[band]
    nb = cv2.boxFilter(outer, -1, size, normalize=False)[band]
    f, b = local_mean(img, inner, nf), local_mean(img, outer, nb)
    d = f - b
    dd = np.einsum("ij,ij->i", d, d)
    alpha = np.clip(np.einsum("ij,ij->i", img[band] - b, d) / np.maximum(dd, 1e-6), 0.0, 1.0)
    ok = (nf > 0) & (nb > 0) & (dd > min_contrast**2)
    return alpha, d, dd, b, ok


def object_coverage(
    image_rgb: np.ndarray,
    mask: np.ndarray,
    *,
    band_px: int = 2,
    window_px: int | None = None,
    min_contrast: float = 20.0,
    inner_band_px: int | None = None,
    chroma: bool = False,
    max_residual: float | None = None,
    by_area: bool = False,
) -> tuple[np.ndarray, tuple[slice, slice]]:
    """The covered fraction (h, w) float32 of the pixels of ``mask`` ((H, W) bool) in the
    box around it (returned as ``(rows, cols)`` slices of the image): 1 deeper inside
    than the band, 0 farther out, unmixed colour on the band. The band reaches
    ``inner_band_px`` inside the mask (default ``band_px``) and ``band_px`` outside.
    window_px: the local means' box side (default ``2 band_px + 3``: a pixel in the
    band's middle sees both sides). chroma: unmix ``chromaticity`` (``min_contrast`` in
    its units) instead of RGB. max_residual: a band pixel farther than this fraction of
    ``|f - b|`` from the line through ``f`` and ``b`` is a third colour, neither a blend
    of the object nor of its background (the black of the opening under the peg, between
    the peg's green and the fixture's red), and is not the object's.
    by_area: with ``chroma``, map the unmixed chromaticity fraction back to the
    covered area by the brightnesses of the pixel and of its nearest object pixels
    (``band_area``; better on blurred and noisy frames)."""
    if window_px is None:
        window_px = 2 * band_px + 3
    inner_band_px = band_px if inner_band_px is None else inner_band_px
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return np.zeros((0, 0), np.float32), (slice(0, 0), slice(0, 0))
    rows, cols = _box(ys, xs, mask.shape, max(band_px, inner_band_px) + window_px)
    m = mask[rows, cols].astype(np.uint8)
    img = image_rgb[rows, cols].astype(np.float32)
    bright = np.maximum(img.sum(axis=2), DARK_SUM) if chroma else None
    if chroma:
        img = chromaticity(img)
    inner = cv2.erode(m, KERNEL, iterations=inner_band_px, borderValue=0).astype(np.float32)
    outer = 1.0 - cv2.dilate(m, KERNEL, iterations=band_px).astype(np.float32)
    cov = inner.copy()
    band = (inner == 0) & (outer == 0)
    if not band.any():
        return cov, (rows, cols)
    alpha, d, dd, b, ok = _unmix(img, inner, outer, band, window_px, min_contrast)
    third = None
    if max_residual is not None:  # a third colour, neither object nor background: not object
        gain = 300.0 / bright[band] if bright is not None else 1.0  # chromaticity's
        noise = noise_sigma(image_rgb[rows, cols]) * gain
        third = third_colour(img[band] - b - alpha[:, None] * d, dd, max_residual, noise)
    if bright is not None and by_area:  # chromaticity blends weigh colours by brightness
        alpha = band_area(alpha, bright, inner > 0, outer > 0, band, window_px=window_px)
    if third is not None:
        alpha = np.where(third, 0.0, alpha)
    cov[band] = np.where(ok, alpha, m[band].astype(np.float32))
    return cov, (rows, cols)


def refine_masks(
    image_rgb: np.ndarray,
    masks: dict[str, np.ndarray],
    *,
    band_px: int = 2,
    window_px: int | None = None,
    chroma: Collection[str] = (),
    inner_band_px: int | None = None,
    chroma_window_px: int | None = None,
    max_residual: float | None = None,
    by_area: bool = False,
) -> dict[str, np.ndarray]:
    """{name: (H, W) bool} -> the same masks with their edges placed by the image
    (``object_coverage`` >= 0.5); disjoint where the input masks are. The objects named
    in ``chroma`` are unmixed by chromaticity, their band reaching ``inner_band_px``
    inside, their colours averaged over ``chroma_window_px`` (default ``window_px``),
    with the third-colour test ``max_residual`` and ``by_area`` (``object_coverage``); the
    others as without these options."""
    h, w = image_rgb.shape[:2]
    best = np.zeros((h, w), np.float32)
    owner = np.full((h, w), -1, np.int16)
    names = list(masks)
    for k, name in enumerate(names):
        by_chroma = name in chroma
        cov, (rows, cols) = object_coverage(
            image_rgb,
            masks[name],
            band_px=band_px,
            window_px=(chroma_window_px or window_px) if by_chroma else window_px,
            inner_band_px=inner_band_px if by_chroma else None,
            chroma=by_chroma,
            max_residual=max_residual if by_chroma else None,
            by_area=by_area and by_chroma,
        )
        if cov.size == 0:
            continue
        sub_best, sub_owner = best[rows, cols], owner[rows, cols]
        take = (cov >= 0.5) & (cov > sub_best)
        sub_best[take] = cov[take]
        sub_owner[take] = k
    return {name: owner == k for k, name in enumerate(names)}
