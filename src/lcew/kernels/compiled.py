"""Compiled (numba) versions of the hot loops of the MI kernel;
:mod:`lcew.kernels.mutual_information` is their numpy oracle and the tests hold both to scikit-learn.

One fused loop per (pair, step): the pair's common valid frames of the look-back window are
gathered once, then each of the four (s, d) x (s, d) combinations is standardised (centred in
float64, scikit-learn's tie-breaking noise added), and for every point a running top-k of
max-norm distances gives ``eps``; a second pass counts the marginal neighbours. No (n, n)
distance matrix is ever stored. ``cache=True``: the JIT cost is paid once per machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lcew.kernels.mutual_information import NOISE_SCALE


@njit(cache=True, nogil=True)
def _standardise(v, n, noise, offset, out):
    """``out[:n]`` = v centred, divided by its std, plus scikit-learn's noise; False if constant."""
    mean = 0.0
    absmean = 0.0
    for q in range(n):
        mean += v[q]
        absmean += abs(v[q])
    mean /= n
    absmean /= n
    var = 0.0
    for q in range(n):
        var += (v[q] - mean) ** 2
    std = np.sqrt(var / n)
    if not std > 1e-12 * max(1.0, abs(mean)):
        return False
    amp = NOISE_SCALE * max(1.0, absmean / std)
    for q in range(n):
        out[q] = (v[q] - mean) / std + amp * noise[offset + q]
    return True


#: the fused k = 3 loops run over a point count rounded up to this many lanes, so that their
#: vector body covers every point: at the default 30-sample window 1.6x faster than with a
#: scalar tail of 6 (the same 820 pairs, both versions in one process); padded columns hold
#: +inf and are never summed
LANES = 8


@njit(cache=True, nogil=True)
def _padded(n):
    return (n + LANES - 1) // LANES * LANES


@njit(cache=True, nogil=True)
def _distances(v, n, out):
    """``out[:n, :n]`` = |v_p - v_q|, the diagonal +inf (a point is not its own neighbour and
    is not counted: inf is neither < eps nor 0); the padding columns ``out[:n, n:]`` +inf
    (``out`` has at least :func:`_padded` ``(n)`` columns)."""
    m = min(_padded(n), out.shape[1])
    for p in range(n):
        vp = v[p]
        for q in range(n):
            out[p, q] = abs(vp - v[q])
        out[p, p] = np.inf
        for q in range(n, m):
            out[p, q] = np.inf


@njit(cache=True, nogil=True)
def _ksg(dx, dy, n, k, table, best, vbuf, cnt):
    """KSG estimate (nats, clipped at 0) from symmetric marginal distance matrices ``dx, dy``
    (any k; :func:`_ksg4_k3` is the fused path of the default k = 3).

    The loops run over neighbours q outside and points p inside, so that every inner loop is
    branch-free over contiguous memory (SIMD): ``best (k, n)`` is each point's running sorted
    top-k of joint distances, ``cnt (2, n)`` its marginal neighbour counts.
    """
    for m in range(k):
        for p in range(n):
            best[m, p] = np.inf
    for q in range(n):
        rx, ry = dx[q], dy[q]  # = column q: the matrices are symmetric
        for p in range(n):
            vbuf[p] = max(rx[p], ry[p])
        for m in range(k):  # insertion by a sorting network
            bm = best[m]
            for p in range(n):
                lo = min(bm[p], vbuf[p])
                vbuf[p] = max(bm[p], vbuf[p])
                bm[p] = lo
    eps = best[k - 1]
    for p in range(n):
        cnt[0, p] = 0
        cnt[1, p] = 0
    for q in range(n):
        rx, ry = dx[q], dy[q]
        for p in range(n):
            # strictly closer than eps (sklearn's radius nextafter(eps, 0)); eps = 0 counts
            # exact duplicates; the diagonal (inf) never counts
            cnt[0, p] += (rx[p] < eps[p]) | (rx[p] == 0.0)
            cnt[1, p] += (ry[p] < eps[p]) | (ry[p] == 0.0)
    acc = 0.0
    for p in range(n):
        acc += table[cnt[0, p] + 1] + table[cnt[1, p] + 1]
    mi = table[n] + table[k] - acc / n
    return mi if mi > 0.0 else 0.0


@njit(cache=True, nogil=True)
def _ksg4_k3(dx, dy, n, table, best, cnt):
    """max over the 4 combinations (s_i, d_i) x (s_j, d_j) of the KSG estimate, k = 3, in one
    pass over the neighbours: the four marginal rows of a neighbour are loaded once.
    ``dx, dy (2, w, W)``: each vehicle's distances per variable, with ``W >=`` :func:`_padded`
    ``(n)`` columns (+inf beyond ``n``); ``best (4, 3, W)``, ``cnt (4, 2, W)``. The point loops run
    over the padded count: a padded point's top-k and counts are computed and never used."""
    m = (n + LANES - 1) // LANES * LANES  # _padded(n), inline: the loops vectorise on it
    for c in range(4):
        for r in range(3):
            for p in range(m):
                best[c, r, p] = np.inf
    for q in range(n):
        xs, xd, ys, yd = dx[0, q], dx[1, q], dy[0, q], dy[1, q]
        for c in range(4):
            rx = xs if c < 2 else xd
            ry = ys if c % 2 == 0 else yd
            b0, b1, b2 = best[c, 0], best[c, 1], best[c, 2]
            for p in range(m):
                v = max(rx[p], ry[p])
                lo = min(b0[p], v)
                v = max(b0[p], v)
                b0[p] = lo
                lo = min(b1[p], v)
                v = max(b1[p], v)
                b1[p] = lo
                b2[p] = min(b2[p], v)
    for c in range(4):
        for p in range(m):
            cnt[c, 0, p] = 0
            cnt[c, 1, p] = 0
    for q in range(n):
        xs, xd, ys, yd = dx[0, q], dx[1, q], dy[0, q], dy[1, q]
        for c in range(4):
            rx = xs if c < 2 else xd
            ry = ys if c % 2 == 0 else yd
            eps = best[c, 2]
            cx, cy = cnt[c, 0], cnt[c, 1]
            for p in range(m):
                cx[p] += (rx[p] < eps[p]) | (rx[p] == 0.0)
                cy[p] += (ry[p] < eps[p]) | (ry[p] == 0.0)
    top = 0.0
    for c in range(4):
        acc = 0.0
        for p in range(n):
            acc += table[cnt[c, 0, p] + 1] + table[cnt[c, 1, p] + 1]
        mi = table[n] + table[3] - acc / n
        if mi > top:
            top = mi
    return top


@njit(cache=True, nogil=True)
def _prepare(raw, n, noise, offset, std, flag, dist):
    """One vehicle's two variables standardised (``std (2, w)``, ``flag (2,)``: not constant)
    and their distance matrices (``dist (2, w, W)``, W >= the padded n), its noise starting at ``offset``."""
    for c in range(2):
        flag[c] = _standardise(raw[c], n, noise, offset, std[c])
        if flag[c]:
            _distances(std[c], n, dist[c])


@njit(cache=True, nogil=True)
def ksg_adjacency_entries(sig, ok, ends, ti, ii, jj, keys, window, k, min_samples, noise, table, reuse=True):
    """MI entry (max over the 4 variable combinations) of each (step, i, j) triple.

    ``sig (N, L, 2)`` float64 signal, ``ok (N, L)`` validity, ``ends (T,)`` the last frame of
    each step's window; triple p is ``(ti[p], ii[p], jj[p])``. The vehicle with the smaller
    ``keys`` value (track id) plays scikit-learn's x (the first noise values), so an entry
    does not depend on the order the vehicles are listed in. Returns ``(P,)`` nats.

    A vehicle valid over a whole window has the same standardised variables and distance
    matrices in every pair of that step whose partner is valid throughout too (they depend only
    on its own samples and on whether it plays x or y), so with ``reuse`` they are computed once
    per (vehicle, role, step): a third of the work of a full pair. ``reuse=False`` recomputes
    them per pair (the benchmark's baseline); the results are identical.
    """
    n_pairs = len(ti)
    n_veh = sig.shape[0]
    out = np.zeros(n_pairs)
    raw = np.empty((2, 2, window))
    std = np.empty((2, 2, window))
    wide = _padded(window)  # the distance rows' length (LANES)
    dist = np.empty((2, 2, window, wide))
    flag = np.zeros((2, 2), dtype=np.bool_)
    best = np.empty((k, window))
    vbuf = np.empty(window)
    cnt = np.empty((2, window), dtype=np.int64)
    best4 = np.empty((4, 3, wide))
    cnt4 = np.empty((4, 2, wide), dtype=np.int64)
    need = max(min_samples, k + 1)
    # per (vehicle, role x / y): the window end its distances were computed for (-1: none)
    n_cache = n_veh if reuse else 0
    cached_end = np.full((n_cache, 2), -1, dtype=np.int64)
    c_std = np.empty((n_cache, 2, 2, window))
    c_flag = np.zeros((n_cache, 2, 2), dtype=np.bool_)
    c_dist = np.empty((n_cache, 2, 2, window, wide))
    for p in range(n_pairs):
        end = ends[ti[p]]
        i, j = ii[p], jj[p]
        if keys[j] < keys[i]:
            i, j = j, i
        n = 0
        for f in range(end - window + 1, end + 1):
            if f >= 0 and ok[i, f] and ok[j, f]:
                for c in range(2):
                    raw[0, c, n] = sig[i, f, c]
                    raw[1, c, n] = sig[j, f, c]
                n += 1
        if n < need:
            continue
        # vehicle i's variables take the first n noise values, j's the next n (x then y)
        if reuse and n == window:
            for role, v in ((0, i), (1, j)):
                if cached_end[v, role] != end:
                    _prepare(raw[role], n, noise, role * n, c_std[v, role], c_flag[v, role], c_dist[v, role])
                    cached_end[v, role] = end
            dx, dy, fx, fy = c_dist[i, 0], c_dist[j, 1], c_flag[i, 0], c_flag[j, 1]
        else:
            _prepare(raw[0], n, noise, 0, std[0], flag[0], dist[0])
            _prepare(raw[1], n, noise, n, std[1], flag[1], dist[1])
            dx, dy, fx, fy = dist[0], dist[1], flag[0], flag[1]
        if k == 3 and fx[0] and fx[1] and fy[0] and fy[1]:
            out[p] = _ksg4_k3(dx, dy, n, table, best4, cnt4)
            continue
        top = 0.0
        for a in range(2):
            if not fx[a]:
                continue
            for b in range(2):
                if not fy[b]:
                    continue
                mi = _ksg(dx[a], dy[b], n, k, table, best, vbuf, cnt)
                if mi > top:
                    top = mi
        out[p] = top
    return out
