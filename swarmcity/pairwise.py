"""numpy's pairwise summation, bit for bit, for numba kernels.

``np.add.reduce`` of a float64 vector sums in blocks of 8 partial sums and halves arrays longer
than 128 (numpy's ``pairwise_sum``, loops_utils.h.src). A kernel that states a sum the way the
numpy reference does (B2's repulsion over neighbours, spec algorithm.md §3.2) calls
:func:`pairwise_sum` so that its result does not move in the last bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["pairwise_sum"]


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
def pairwise_sum(a: FloatArray) -> float:
    """``np.add.reduce`` of a contiguous (n,) float64 array, bit for bit."""
    n = a.shape[0]
    if n == 0:
        return 0.0
    return _pairwise(a, 0, n)
