"""Compiled (numba) all-pairs OBB conflict test; :func:`lcew.risk.warnings.pair_hits_numpy`
is its numpy oracle (same arithmetic in the same order, so identical verdicts), and the tests
hold both to shapely.

One loop over (pair, frame): a bounding-circle broad phase, then the separating-axis test of
the rear vehicle's box lengthened forward by ``speed x THW`` (eq. 5) against the front one.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _separated_on(ax0, ax1, dx, dy, ua0, ua1, na0, na1, ha, wa, ub0, ub1, nb0, nb1, hb, wb):
    dist = abs(dx * ax0 + dy * ax1)
    ra = ha * abs(ua0 * ax0 + ua1 * ax1) + wa * abs(na0 * ax0 + na1 * ax1)
    rb = hb * abs(ub0 * ax0 + ub1 * ax1) + wb * abs(nb0 * ax0 + nb1 * ax1)
    return dist > ra + rb + 1e-9


@njit(cache=True, nogil=True)
def obb_pair_hits(centre, psi, speed, length, width, thw, pi, pj):
    """``hit (P, F)``: the boxes of pair ``(pi[p], pj[p])`` overlap at frame f.

    ``centre (N, F, 2)``, ``psi (N, F)``, ``speed (N, F)`` (the rear box's extension speed),
    ``length, width (N,)``, ``thw (P,)`` the THW buffer of each pair (0: physical boxes).
    The rear vehicle of a pair at a frame is the one with the smaller s (the first on ties).
    """
    n_pairs = len(pi)
    n_frames = centre.shape[1]
    hit = np.zeros((n_pairs, n_frames), dtype=np.bool_)
    for p in range(n_pairs):
        i, j = pi[p], pj[p]
        buf = thw[p]
        for f in range(n_frames):
            # broad phase: a box lies within hypot(L/2 + v*THW, W/2) of its centre
            vi = max(speed[i, f], 0.0)
            vj = max(speed[j, f], 0.0)
            ri = np.hypot(0.5 * length[i] + vi * buf, 0.5 * width[i])
            rj = np.hypot(0.5 * length[j] + vj * buf, 0.5 * width[j])
            ddx = centre[i, f, 0] - centre[j, f, 0]
            ddy = centre[i, f, 1] - centre[j, f, 1]
            if np.sqrt(ddx * ddx + ddy * ddy) > ri + rj + 1e-9:
                continue
            if centre[i, f, 0] <= centre[j, f, 0]:
                r, q = i, j
            else:
                r, q = j, i
            extra = max(speed[r, f], 0.0) * buf
            ua0, ua1 = np.cos(psi[r, f]), np.sin(psi[r, f])
            ub0, ub1 = np.cos(psi[q, f]), np.sin(psi[q, f])
            na0, na1 = -ua1, ua0
            nb0, nb1 = -ub1, ub0
            ca0 = centre[r, f, 0] + 0.5 * extra * ua0
            ca1 = centre[r, f, 1] + 0.5 * extra * ua1
            dx = centre[q, f, 0] - ca0
            dy = centre[q, f, 1] - ca1
            ha, wa = 0.5 * (length[r] + extra), 0.5 * width[r]
            hb, wb = 0.5 * length[q], 0.5 * width[q]
            if _separated_on(ua0, ua1, dx, dy, ua0, ua1, na0, na1, ha, wa, ub0, ub1, nb0, nb1, hb, wb):
                continue
            if _separated_on(na0, na1, dx, dy, ua0, ua1, na0, na1, ha, wa, ub0, ub1, nb0, nb1, hb, wb):
                continue
            if _separated_on(ub0, ub1, dx, dy, ua0, ua1, na0, na1, ha, wa, ub0, ub1, nb0, nb1, hb, wb):
                continue
            if _separated_on(nb0, nb1, dx, dy, ua0, ua1, na0, na1, ha, wa, ub0, ub1, nb0, nb1, hb, wb):
                continue
            hit[p, f] = True
    return hit
