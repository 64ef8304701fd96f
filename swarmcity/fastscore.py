"""Fused numba scorer of the default BB-SvA behaviours B1-B6 + fusion + argmax (spec §3.2-§3.3).

Bit-identical to :func:`swarmcity.behaviours.score_all`, :func:`swarmcity.decision.fuse` and
:func:`swarmcity.decision.argmax_ties` (tests/swarmcity/test_bit_identity.py, and
test_fast_paths.py compares both on random contexts): every float operation is repeated in
numpy's order, including numpy's pairwise summation of ``sum`` over the neighbour axis of B2
(:func:`np_sum`). Used by the ``bbsva`` strategy only while the behaviour registry holds the six
default scorers (a plugged-in behaviour falls back to the numpy path).

Shapes: D deciding agents, 8 candidates, N neighbours, K far-field offsets, (M, NI, NJ) maps.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["AVAILABLE", "np_sum", "score_fuse"]

try:  # pragma: no cover - exercised when numba is present
    import numba

    @numba.njit(cache=True, nogil=True)
    def _pairwise_leaf(a: FloatArray, off: int, n: int) -> float:
        """numpy's pairwise_sum of a[off:off+n] for n <= 128 (loops_utils.h.src)."""
        if n < 8:
            res = -0.0
            for i in range(n):
                res += a[off + i]
            return res
        r0, r1, r2, r3 = a[off], a[off + 1], a[off + 2], a[off + 3]
        r4, r5, r6, r7 = a[off + 4], a[off + 5], a[off + 6], a[off + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[off + i]
            r1 += a[off + i + 1]
            r2 += a[off + i + 2]
            r3 += a[off + i + 3]
            r4 += a[off + i + 4]
            r5 += a[off + i + 5]
            r6 += a[off + i + 6]
            r7 += a[off + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[off + i]
            i += 1
        return res

    @numba.njit(cache=True, nogil=True)
    def _pairwise(a: FloatArray, off: int, n: int) -> float:
        """numpy's pairwise_sum of a[off:off+n]: halves (n2 = n/2 rounded down to a multiple
        of 8) until n <= 128, evaluated with an explicit stack (no recursion)."""
        if n <= 128:
            return _pairwise_leaf(a, off, n)
        st_off = np.empty(128, np.int64)
        st_n = np.empty(128, np.int64)
        st_state = np.zeros(128, np.int64)  # 0 new, 1 left done
        st_left = np.empty(128)
        vals = np.empty(128)
        top = 0
        st_off[0], st_n[0], st_state[0] = off, n, 0
        result = 0.0
        have = False
        while top >= 0:
            if have:  # a child finished with value ``result``
                have = False
                if st_state[top] == 1:
                    st_left[top] = result
                    st_state[top] = 2
                    n2 = st_n[top] // 2
                    n2 -= n2 % 8
                    top += 1
                    st_off[top] = st_off[top - 1] + n2
                    st_n[top] = st_n[top - 1] - n2
                    st_state[top] = 0
                    continue
                result = st_left[top] + result
                top -= 1
                have = True
                continue
            m = st_n[top]
            if m <= 128:
                result = _pairwise_leaf(a, st_off[top], m)
                top -= 1
                have = True
                continue
            st_state[top] = 1
            n2 = m // 2
            n2 -= n2 % 8
            top += 1
            st_off[top] = st_off[top - 1]
            st_n[top] = n2
            st_state[top] = 0
        vals[0] = result
        return vals[0]

    @numba.njit(cache=True, nogil=True)
    def np_sum(a: FloatArray) -> float:
        """``np.add.reduce`` of a contiguous (n,) float64 array, bit for bit."""
        n = a.shape[0]
        if n == 0:
            return 0.0
        return _pairwise(a, 0, n)

    @numba.njit(cache=True, nogil=True)
    def _minmax_row(x: FloatArray, valid: BoolArray, out: FloatArray) -> None:
        big = math.inf
        top = -math.inf
        for j in range(x.shape[0]):
            if valid[j]:
                big = min(big, x[j])
                top = max(top, x[j])
        span = top - big
        ok = math.isfinite(span) and span > 0
        for j in range(x.shape[0]):
            if not valid[j]:
                out[j] = 0.0
            elif ok:
                out[j] = (x[j] - big) / span
            else:
                out[j] = 0.5

    @numba.njit(cache=True, nogil=True)
    def _clip(v: int, hi: int) -> int:
        return min(max(v, 0), hi)

    @numba.njit(cache=True, nogil=True)
    def _inside(ci: int, cj: int, ni: int, nj: int, valid_cells: BoolArray) -> bool:
        """Whether search cell (ci, cj) lies in the (ni, nj) grid and is a valid cell."""
        return (
            ci >= 0
            and ci < ni
            and cj >= 0
            and cj < nj
            and valid_cells[_clip(ci, ni - 1), _clip(cj, nj - 1)]
        )

    @numba.njit(cache=True, nogil=True)
    def score_fuse(
        owner: IntArray,
        task: IntArray,
        goal: IntArray,
        prev: IntArray,
        has_prev: BoolArray,
        cand: IntArray,
        valid: BoolArray,
        c_goal: FloatArray,
        c_cand: FloatArray,
        q: FloatArray,
        ok: BoolArray,
        nxt: IntArray,
        f_env: FloatArray,
        f_tl1: FloatArray,
        f_tl2: FloatArray,
        f_pl1: FloatArray,
        f_pl2: FloatArray,
        kappa: FloatArray,
        d_inv: FloatArray,
        valid_cells: BoolArray,
        ff: IntArray,
        u_random: FloatArray,
        d_r: float,
        n_s: int,
        d_b: float,
        weights: FloatArray,
        u_tie: FloatArray,
        scores: FloatArray,
        values: FloatArray,
        idx: IntArray,
        tie: BoolArray,
    ) -> None:
        """Scores (D, 6, 8), fused values (D, 8) and chosen index / tie (D,) in place.

        ``f_env`` (M, NI, NJ) is environment/P; ``f_tl1``/``f_tl2`` and ``f_pl1``/``f_pl2`` the
        traffic and pedestrian L1/L2 means (a dummy (1, 1, 1) array for an absent task);
        ``kappa`` (3,) per task code. Task codes 0 environment, 1 traffic, 2 pedestrians.
        """
        d_n = goal.shape[0]
        n_nb = q.shape[1]
        ni, nj = valid_cells.shape
        n_ff = ff.shape[0]
        x1 = np.empty(8)
        x2 = np.empty(8)
        m1 = np.empty(8)
        m2 = np.empty(8)
        r = np.empty(n_nb)
        tf = np.empty(n_ff)
        ex = np.empty(8)
        ey = np.empty(8)
        for d in range(d_n):
            o = owner[d]
            tk = task[d]
            f_l1 = f_pl1 if tk == 2 else f_tl1
            f_l2 = f_pl2 if tk == 2 else f_tl2
            # B1 (spec §4)
            for j in range(8):
                ci = _clip(cand[d, j, 0], ni - 1)
                cj = _clip(cand[d, j, 1], nj - 1)
                if tk == 0:
                    x1[j] = f_env[o, ci, cj]
                else:
                    x1[j] = f_l1[o, ci, cj]
                    x2[j] = f_l2[o, ci, cj]
            _minmax_row(x1, valid[d], m1)
            if tk == 0:
                for j in range(8):
                    scores[d, 0, j] = m1[j]
            elif tk == 1 or tk == 2:
                _minmax_row(x2, valid[d], m2)
                for j in range(8):
                    scores[d, 0, j] = (1.0 - kappa[tk]) * m1[j] + kappa[tk] * m2[j]
            else:
                for j in range(8):
                    scores[d, 0, j] = 0.0
            # B2 keep distance
            for j in range(8):
                for k in range(n_nb):
                    dx = c_cand[d, j, 0] - q[d, k, 0]
                    dy = c_cand[d, j, 1] - q[d, k, 1]
                    dist = math.sqrt(dx * dx + dy * dy)
                    if ok[d, k]:
                        t = max(0.0, 1.0 - dist / d_r)
                        r[k] = t * t
                    else:
                        r[k] = 0.0
                b = 1.0 - min(1.0, np_sum(r))
                taken = False
                for k in range(n_nb):
                    if ok[d, k] and cand[d, j, 0] == nxt[d, k, 0] and cand[d, j, 1] == nxt[d, k, 1]:
                        taken = True
                scores[d, 1, j] = 0.0 if taken else b
            # B3 straight (e shared with B5)
            for j in range(8):
                exj = c_cand[d, j, 0] - c_goal[d, 0]
                eyj = c_cand[d, j, 1] - c_goal[d, 1]
                ne = max(math.sqrt(exj * exj + eyj * eyj), 1e-12)
                ex[j] = exj / ne
                ey[j] = eyj / ne
            ux = float(goal[d, 0] - prev[d, 0])
            uy = float(goal[d, 1] - prev[d, 1])
            nu = math.sqrt(ux * ux + uy * uy)
            has = has_prev[d] and nu > 0
            if has:
                ux = ux / max(nu, 1e-12)
                uy = uy / max(nu, 1e-12)
            else:
                ux = 0.0
                uy = 0.0
            for j in range(8):
                if not has:
                    scores[d, 2, j] = 0.5
                    continue
                x = (1.0 + (ux * ex[j] + uy * ey[j])) / 2.0
                if n_s == 1:
                    scores[d, 2, j] = x
                elif n_s == 2:
                    scores[d, 2, j] = x * x
                else:
                    scores[d, 2, j] = math.pow(x, float(n_s))
            # B4 borders
            for j in range(8):
                ci = _clip(cand[d, j, 0], ni - 1)
                cj = _clip(cand[d, j, 1], nj - 1)
                scores[d, 3, j] = min(1.0, d_inv[ci, cj] / d_b)
            # B5 far field
            flat = True
            best = 0
            if n_ff > 0:
                fmax1 = -math.inf
                fmax2 = -math.inf
                for kk in range(n_ff):
                    ci = goal[d, 0] + ff[kk, 0]
                    cj = goal[d, 1] + ff[kk, 1]
                    inside = _inside(ci, cj, ni, nj, valid_cells)
                    cci = _clip(ci, ni - 1)
                    ccj = _clip(cj, nj - 1)
                    if tk == 0:
                        tf[kk] = f_env[o, cci, ccj] if inside else -math.inf
                    else:
                        a1 = f_l1[o, cci, ccj]
                        a2 = f_l2[o, cci, ccj]
                        if inside:
                            fmax1 = max(fmax1, a1)
                            fmax2 = max(fmax2, a2)
                        tf[kk] = a1 if inside else math.nan  # placeholder, filled below
                if tk != 0:
                    ok1 = math.isfinite(fmax1) and fmax1 > 0
                    ok2 = math.isfinite(fmax2) and fmax2 > 0
                    w1 = 1.0 - kappa[tk]
                    w2 = kappa[tk]
                    for kk in range(n_ff):
                        ci = goal[d, 0] + ff[kk, 0]
                        cj = goal[d, 1] + ff[kk, 1]
                        inside = _inside(ci, cj, ni, nj, valid_cells)
                        if not inside:
                            tf[kk] = -math.inf
                            continue
                        cci = _clip(ci, ni - 1)
                        ccj = _clip(cj, nj - 1)
                        t1 = w1 * f_l1[o, cci, ccj] / fmax1 if ok1 else 0.0
                        t2 = w2 * f_l2[o, cci, ccj] / fmax2 if ok2 else 0.0
                        tf[kk] = (0.0 + t1) + t2
                tmax = -math.inf
                tmin = math.inf
                best = 0
                for kk in range(n_ff):
                    if tf[kk] > tmax:
                        tmax = tf[kk]
                        best = kk
                    if tf[kk] != -math.inf:  # inside
                        tmin = min(tmin, tf[kk])
                flat = (not math.isfinite(tmax)) or tmax <= tmin
            if flat:
                for j in range(8):
                    scores[d, 4, j] = 0.5
            else:
                sx = float(ff[best, 0])
                sy = float(ff[best, 1])
                ns = max(math.sqrt(sx * sx + sy * sy), 1e-12)
                sx = sx / ns
                sy = sy / ns
                for j in range(8):
                    scores[d, 4, j] = (1.0 + (sx * ex[j] + sy * ey[j])) / 2.0
            # B6 random
            for j in range(8):
                scores[d, 5, j] = u_random[d, j]
            # fusion (spec §3.3) and argmax with random ties
            top = -math.inf
            for j in range(8):
                v = 0.0
                for bb in range(6):
                    v = v + weights[bb] * scores[d, bb, j]
                values[d, j] = v if valid[d, j] else -math.inf
                top = max(top, values[d, j])
            n_top = 0
            for j in range(8):
                if values[d, j] == top and math.isfinite(values[d, j]):
                    n_top += 1
            pick = min(int(u_tie[d] * n_top), max(n_top - 1, 0))
            idx[d] = -1
            rank = -1
            for j in range(8):
                if values[d, j] == top and math.isfinite(values[d, j]):
                    rank += 1
                    if rank == pick:
                        idx[d] = j
                        break
            tie[d] = n_top > 1

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised when numba is absent
    AVAILABLE = False
