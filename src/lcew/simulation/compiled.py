"""Compiled (numba) leader search and DRAC of every vehicle-step of a run;
:func:`lcew.simulation.metrics.leader_drac_numpy` is its numpy oracle (the same arithmetic in the
same order, so identical values: the tests compare them exactly).

The numpy version builds each step's all-pairs matrices and a DataFrame per step: ~9,000 steps
of a 15-min measured period cost seconds of every closed-loop cell after SUMO is done. Here one
loop over the steps, and over the vehicles of a step, with nothing allocated inside.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def step_leaders(starts, x, y, half_l, half_w, v, min_overlap_m, prt_s):
    """Per row (vehicle-step; rows grouped by step, ``starts`` the first row of each step and
    the end): the row of its leader (-1: none), the bumper-to-bumper gap (NaN without a
    leader), DRAC, TTC, MDRAC and whether a laterally overlapping car ahead already overlaps
    its box. The leader is the nearest (smallest positive gap) car ahead that overlaps it
    laterally by at least ``min_overlap_m``; on equal gaps the first listed."""
    n = len(x)
    lead = np.full(n, -1, dtype=np.int64)
    gap = np.full(n, np.nan)
    drac = np.zeros(n)
    ttc = np.full(n, np.inf)
    mdrac = np.zeros(n)
    boxed = np.zeros(n, dtype=np.bool_)
    for k in range(len(starts) - 1):
        lo, hi = starts[k], starts[k + 1]
        for i in range(lo, hi):
            best, best_gap = -1, np.inf
            for j in range(lo, hi):
                if not x[j] > x[i]:
                    continue
                if not ((half_w[j] + half_w[i]) - abs(y[j] - y[i]) >= min_overlap_m):  # NaN: no overlap
                    continue
                g = x[j] - x[i] - half_l[j] - half_l[i]
                if g <= 0:
                    boxed[i] = True
                elif g < best_gap:
                    best, best_gap = j, g
            if best < 0:
                continue
            lead[i], gap[i] = best, best_gap
            closing = v[i] - v[best]
            if closing > 0:
                drac[i] = closing * closing / (2 * best_gap)
                t = best_gap / closing
                ttc[i] = t
                margin = t - prt_s
                mdrac[i] = closing / (2.0 * margin) if margin > 0 else np.inf
    return lead, gap, drac, ttc, mdrac, boxed
