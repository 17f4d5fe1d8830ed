"""Compiled (numba) versions of the hot loops of the MI kernel; :mod:`lcew.kernels.mi` is their
numpy oracle and the tests hold both to scikit-learn.

One fused loop per (pair, step): the pair's common valid frames of the look-back window are
gathered once, then each of the four (s, d) x (s, d) combinations is standardised (centred in
float64, scikit-learn's tie-breaking noise added), and for every point a running top-k of
max-norm distances gives ``eps``; a second pass counts the marginal neighbours. No (n, n)
distance matrix is ever stored. ``cache=True``: the JIT cost is paid once per machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lcew.kernels.mi import NOISE_SCALE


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


@njit(cache=True, nogil=True)
def _distances(v, n, out):
    """``out[:n, :n]`` = |v_p - v_q|, the diagonal +inf (a point is not its own neighbour and
    is not counted: inf is neither < eps nor 0)."""
    for p in range(n):
        vp = v[p]
        for q in range(n):
            out[p, q] = abs(vp - v[q])
        out[p, p] = np.inf


@njit(cache=True, nogil=True)
def _ksg(dx, dy, n, k, table, best, vbuf, cnt):
    """KSG estimate (nats, clipped at 0) from symmetric marginal distance matrices ``dx, dy``.

    The loops run over neighbours q outside and points p inside, so that every inner loop is
    branch-free over contiguous memory (SIMD): ``best (k, n)`` is each point's running sorted
    top-k of joint distances, ``cnt (2, n)`` its marginal neighbour counts.
    """
    for m in range(k):
        for p in range(n):
            best[m, p] = np.inf
    if k == 3:                                    # the default, one fused pass per q
        b0, b1, b2 = best[0], best[1], best[2]
        for q in range(n):
            rx, ry = dx[q], dy[q]                 # = column q: the matrices are symmetric
            for p in range(n):
                v = max(rx[p], ry[p])
                lo = min(b0[p], v)
                v = max(b0[p], v)
                b0[p] = lo
                lo = min(b1[p], v)
                v = max(b1[p], v)
                b1[p] = lo
                b2[p] = min(b2[p], v)
    else:
        for q in range(n):
            rx, ry = dx[q], dy[q]
            for p in range(n):
                vbuf[p] = max(rx[p], ry[p])
            for m in range(k):                    # insertion by a sorting network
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
def ksg_adjacency_entries(sig, ok, ends, ti, ii, jj, keys, window, k, min_samples, noise, table):
    """MI entry (max over the 4 variable combinations) of each (step, i, j) triple.

    ``sig (N, L, 2)`` float64 signal, ``ok (N, L)`` validity, ``ends (T,)`` the last frame of
    each step's window; triple p is ``(ti[p], ii[p], jj[p])``. The vehicle with the smaller
    ``keys`` value (track id) plays scikit-learn's x (the first noise values), so an entry
    does not depend on the order the vehicles are listed in. Returns ``(P,)`` nats.
    """
    n_pairs = len(ti)
    out = np.zeros(n_pairs)
    raw = np.empty((2, 2, window))
    std = np.empty((2, 2, window))
    dist = np.empty((2, 2, window, window))
    flag = np.zeros((2, 2), dtype=np.bool_)
    best = np.empty((k, window))
    vbuf = np.empty(window)
    cnt = np.empty((2, window), dtype=np.int64)
    need = max(min_samples, k + 1)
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
        for c in range(2):
            flag[0, c] = _standardise(raw[0, c], n, noise, 0, std[0, c])
            flag[1, c] = _standardise(raw[1, c], n, noise, n, std[1, c])
            for v in range(2):
                if flag[v, c]:
                    _distances(std[v, c], n, dist[v, c])
        top = 0.0
        for a in range(2):
            if not flag[0, a]:
                continue
            for b in range(2):
                if not flag[1, b]:
                    continue
                mi = _ksg(dist[0, a], dist[1, b], n, k, table, best, vbuf, cnt)
                if mi > top:
                    top = mi
        out[p] = top
    return out
