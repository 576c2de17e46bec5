"""Particle colours: viridis of the speed |v|, linear from 0 to SPEED_MAX m/s, clipped.

A fixed scale (not a per-frame percentile) so that one colour means one speed in every
frame and every job: dark purple = at rest, yellow = SPEED_MAX or faster (falling
particles above the bed saturate; the interesting range, the impacts and the settling
bed, is below 1 m/s as the paper notes). `--speed-max` changes it.
"""
from __future__ import annotations

import numpy as np

SPEED_MAX = 1.5  # m/s, default top of the colour scale
COLORMAP_NAME = "viridis"

# matplotlib's viridis sampled at 33 equally spaced points (0, 1/32, ..., 1) as 0xRRGGBB;
# linear interpolation between them is within 2.5/255 of the full 256-entry table.
_VIRIDIS_33 = (
    0x440154, 0x470D60, 0x48186A, 0x482374, 0x472D7B, 0x453781, 0x424086, 0x3E4989,
    0x3B528B, 0x375B8D, 0x33638D, 0x2F6B8E, 0x2C728E, 0x297A8E, 0x26828E, 0x23898E,
    0x21918C, 0x1F988B, 0x1FA088, 0x22A785, 0x28AE80, 0x32B67A, 0x3FBC73, 0x4EC36B,
    0x5EC962, 0x70CF57, 0x84D44B, 0x98D83E, 0xADDC30, 0xC2DF23, 0xD8E219, 0xECE51B,
    0xFDE725,
)


def _lut(n: int = 256) -> np.ndarray:
    anchors = np.array([[(c >> 16) & 255, (c >> 8) & 255, c & 255] for c in _VIRIDIS_33], float)
    xs = np.linspace(0.0, 1.0, anchors.shape[0])
    t = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(t, xs, anchors[:, k]) for k in range(3)], axis=1).round().astype(np.uint8)


VIRIDIS_RGB = _lut()  # (256, 3) uint8
# Packed 0xRRGGBBAA, the layout rerun's Color component uses, opaque.
VIRIDIS_RGBA32 = ((VIRIDIS_RGB[:, 0].astype(np.uint32) << 24) | (VIRIDIS_RGB[:, 1].astype(np.uint32) << 16)
                  | (VIRIDIS_RGB[:, 2].astype(np.uint32) << 8) | np.uint32(0xFF))


def speed_index(velocities: np.ndarray, speed_max: float = SPEED_MAX) -> np.ndarray:
    """Index 0..255 into the colour table for each (N, 3) velocity."""
    v = np.asarray(velocities, dtype=np.float32)
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    scaled = speed * np.float32(255.0 / speed_max)
    return np.clip(scaled, 0.0, 255.0).astype(np.uint8)


def speed_colors(velocities: np.ndarray, speed_max: float = SPEED_MAX) -> np.ndarray:
    """(N,) uint32 packed RGBA colours of the speeds."""
    return VIRIDIS_RGBA32[speed_index(velocities, speed_max)]


def colorbar_image(width: int = 256, height: int = 12) -> np.ndarray:
    """(height, width, 3) uint8 image of the scale, slow on the left, fast on the right."""
    idx = np.linspace(0, 255, width).round().astype(int)
    return np.repeat(VIRIDIS_RGB[idx][None, :, :], height, axis=0)
