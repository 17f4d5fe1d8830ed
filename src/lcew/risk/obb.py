"""Oriented-bounding-box collision tests (paper §2.2, eq. 5), vectorised over any batch shape.

A box is its centre (x, y), heading psi, length (along psi) and width. Two boxes collide
unless one of the four edge normals (both boxes' heading and its perpendicular — the paper's
four detection angles) separates their projections (separating-axis theorem). Touching
boxes collide (as in shapely's ``intersects``).
"""

from __future__ import annotations

import numpy as np


def obb_overlap(
    ca: np.ndarray,
    psi_a: np.ndarray,
    len_a: np.ndarray,
    wid_a: np.ndarray,
    cb: np.ndarray,
    psi_b: np.ndarray,
    len_b: np.ndarray,
    wid_b: np.ndarray,
) -> np.ndarray:
    """True where box a and box b overlap; centres ``(..., 2)``, the rest ``(...)``, broadcast."""
    ua = np.stack([np.cos(psi_a), np.sin(psi_a)], axis=-1)
    ub = np.stack([np.cos(psi_b), np.sin(psi_b)], axis=-1)
    na = np.stack([-ua[..., 1], ua[..., 0]], axis=-1)
    nb = np.stack([-ub[..., 1], ub[..., 0]], axis=-1)
    delta = np.asarray(cb) - np.asarray(ca)
    ha, wa = 0.5 * np.asarray(len_a), 0.5 * np.asarray(wid_a)
    hb, wb = 0.5 * np.asarray(len_b), 0.5 * np.asarray(wid_b)
    separated = np.zeros(np.broadcast_shapes(delta.shape[:-1], ha.shape, hb.shape), dtype=bool)
    for axis in (ua, na, ub, nb):
        dist = np.abs(np.sum(delta * axis, axis=-1))
        ra = ha * np.abs(np.sum(ua * axis, axis=-1)) + wa * np.abs(np.sum(na * axis, axis=-1))
        rb = hb * np.abs(np.sum(ub * axis, axis=-1)) + wb * np.abs(np.sum(nb * axis, axis=-1))
        separated |= dist > ra + rb + 1e-9
    return ~separated


def extend_forward(
    centre: np.ndarray, psi: np.ndarray, length: np.ndarray, speed: np.ndarray, thw_buffer: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5: the box lengthened forward to ``L_O = L + v * THW_buffer``; returns (centre, L_O)."""
    extra = np.maximum(np.asarray(speed, dtype=float), 0.0) * thw_buffer
    u = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    return centre + 0.5 * extra[..., None] * u, np.asarray(length) + extra


def heading_from_path(
    path: np.ndarray, initial: np.ndarray, min_step: float = 0.5, chord: int = 5
) -> np.ndarray:
    """Heading at each predicted frame of paths ``(..., F + 1, 2)`` (the first point the last
    observed position), ``(..., F)``: the direction of the chord from ``chord`` frames earlier
    (or the first point). A chord shorter than ``min_step`` metres keeps the previous heading
    (``initial`` before the first long enough one): at walking pace, drone-like position
    noise (~0.1 m) would otherwise turn the boxes at random."""
    f = path.shape[-2] - 1
    k = np.arange(1, f + 1)
    start = np.maximum(k - chord, 0)
    step = path[..., k, :] - path[..., start, :]
    moving = np.linalg.norm(step, axis=-1) >= min_step
    psi = np.arctan2(step[..., 1], step[..., 0])
    idx = np.maximum.accumulate(np.where(moving, np.arange(f), -1), axis=-1)
    carried = np.take_along_axis(psi, np.maximum(idx, 0), axis=-1)
    return np.where(idx >= 0, carried, np.asarray(initial)[..., None])


def ttc(gap: np.ndarray, v_follower: np.ndarray, v_leader: np.ndarray) -> np.ndarray:
    """Time to collision of a follower behind a leader (bumper-to-bumper ``gap``); inf when
    not closing; NaN where the boxes already overlap longitudinally (gap <= 0)."""
    closing = np.asarray(v_follower, dtype=float) - np.asarray(v_leader, dtype=float)
    gap = np.asarray(gap, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(closing > 0, gap / closing, np.inf)
    return np.where(gap <= 0, np.nan, out)


def drac(gap: np.ndarray, v_follower: np.ndarray, v_leader: np.ndarray) -> np.ndarray:
    """Deceleration rate to avoid a crash, ``(v_f - v_l)^2 / (2 gap)``; 0 when not closing."""
    closing = np.asarray(v_follower, dtype=float) - np.asarray(v_leader, dtype=float)
    gap = np.asarray(gap, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where((closing > 0) & (gap > 0), closing**2 / (2 * gap), 0.0)
    return np.where((closing > 0) & (gap <= 0), np.inf, out)
