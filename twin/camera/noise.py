"""Sensor noise: what the Xtion-like sensor makes of a clean render (RGB read noise, axial depth noise, missing
depth at edges and out of range)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.special import ndtri

from twin.camera.config import CameraConfig, DepthNoiseConfig


def axial_sigma(z: np.ndarray, noise: DepthNoiseConfig) -> np.ndarray:
    """Standard deviation of the depth error at range z (Nguyen et al. 2012), m."""
    return noise.axial_sigma_m + noise.axial_sigma_quadratic * (np.asarray(z) - noise.axial_reference_m) ** 2


_NORMAL_QUANTILES = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
"""65536 equiprobable quantiles of the standard normal (the tails cut at 4.3 sigma)."""


def pixel_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal float32 noise for every pixel of an image, by looking 16-bit uniform draws up in
    `_NORMAL_QUANTILES`: ~5x cheaper than `rng.standard_normal` and as good for sensor noise (a pixel's
    noise only has to look Gaussian); a 224x224 frame's colour and depth noise went from ~10 ms to ~3 ms."""
    return _NORMAL_QUANTILES[rng.integers(0, 65536, shape, dtype=np.uint16)]


def sense_rgb(rgb: np.ndarray, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """Ideal colour (H, W, 3) uint8 -> with additive Gaussian read noise of `noise_std` levels, rounded."""
    if noise_std <= 0:
        return rgb
    noisy = pixel_normal(rng, rgb.shape)
    noisy *= noise_std
    noisy += rgb
    return np.clip(np.rint(noisy, out=noisy), 0, 255, out=noisy).astype(np.uint8)


_NEIGHBOURS = np.ones((3, 3), np.uint8)


def sense_depth(z: np.ndarray, config: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """Ideal depth (m, inf = nothing) -> what the sensor reports: uint16 mm, 0 = no reading.

    Order of the effects: missing pixels at discontinuities (found on the ideal depth), axial
    Gaussian noise, disparity quantisation, random dropout, and the range gate. float32 throughout
    (0.1 um at the table's range, far below the 1 mm output step).
    """
    noise = config.noise
    out = np.array(z, dtype=np.float32)
    missing = ~np.isfinite(out)
    if noise is not None:
        finite = np.where(missing, np.float32(config.clip_far_m), out)
        spread = cv2.dilate(finite, _NEIGHBOURS) - cv2.erode(finite, _NEIGHBOURS)  # 3x3 max - min
        missing |= (spread > noise.edge_jump_m) & (rng.random(out.shape, dtype=np.float32) < noise.edge_dropout)
        missing |= rng.random(out.shape, dtype=np.float32) < noise.dropout
        safe = np.where(missing, np.float32(1.0), out)
        noisy = safe + pixel_normal(rng, out.shape) * axial_sigma(safe, noise).astype(np.float32, copy=False)
        # Disparity d = f b / z is measured in steps of disparity_step_px: z snaps to f b / (k step).
        fb = np.float32(config.focal_px * noise.baseline_m)
        step = np.float32(noise.disparity_step_px)
        steps = np.maximum(np.rint(fb / (np.maximum(noisy, np.float32(1e-3)) * step)), np.float32(1.0))
        out = fb / (steps * step)
    out[missing | (out < config.min_range_m) | (out > config.max_range_m)] = 0.0
    return np.rint(out * np.float32(1000.0)).astype(np.uint16)
