"""Quantisation of the gridded maps and truth fields of a log (``value = offset + scale * code``,
one code kept for NaN) and the block mean that coarsens the truth fields before they are stored.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Integer dtypes a quantised grid is stored in.
QUANTISED_DTYPES: dict[str, np.dtype[Any]] = {"uint8": np.dtype("u1"), "uint16": np.dtype("<u2")}


def quantise(values: Any, dtype: str) -> tuple[NDArray[Any], float, float, int]:
    """Linear quantisation of a float array into ``dtype`` (``uint8`` | ``uint16``).

    Returns (codes, scale, offset, nan_code): codes in [0, nan_code - 1] map the finite range
    [min, max] linearly; NaN/inf become ``nan_code``. Error at most ``scale / 2``.
    """
    np_dtype = QUANTISED_DTYPES[dtype]
    nan_code = int(np.iinfo(np_dtype).max)
    v = np.ascontiguousarray(values, dtype=np.float64)
    levels = nan_code - 1
    flat = v.reshape(-1)
    lo, hi = _finite_range_nb(flat)
    scale = (hi - lo) / levels if hi > lo else 1.0
    codes = np.empty(v.shape, dtype=np_dtype)
    _codes_nb(flat, lo, scale, float(levels), nan_code, codes.reshape(-1))
    return codes, scale, lo, nan_code


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _finite_range_nb(flat: FloatArray) -> tuple[float, float]:
    """(min, max) of the finite values of ``flat``, (0, 0) if there is none."""
    lo = hi = 0.0
    seen = False
    for n in range(flat.shape[0]):
        x = flat[n]
        if not np.isfinite(x):
            continue
        if not seen:
            lo = hi = x
            seen = True
        elif x < lo:
            lo = x
        elif x > hi:
            hi = x
    return lo, hi


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _codes_nb(
    flat: FloatArray, lo: float, scale: float, levels: float, nan_code: int, out: NDArray[Any]
) -> None:
    """code = clip(rint((x - lo) / scale), 0, levels) into ``out``; non-finite x -> nan_code."""
    for n in range(flat.shape[0]):
        x = flat[n]
        if not np.isfinite(x):
            out[n] = nan_code
            continue
        c = np.rint((x - lo) / scale)
        out[n] = min(max(c, 0.0), levels)


def dequantise(codes: NDArray[Any], scale: float, offset: float, nan_code: int) -> FloatArray:
    """Inverse of :func:`quantise` (float64, NaN where ``code == nan_code``)."""
    out = offset + scale * codes.astype(np.float64)
    out[codes == nan_code] = np.nan
    return out


def coarsen(values: Any, factor: int) -> FloatArray:
    """Block mean of an (nx, ny) array over ``factor`` x ``factor`` cells (NaN-aware).

    The array is padded with NaN up to a multiple of ``factor``; result shape ceil(n / factor).
    """
    v = np.asarray(values, dtype=np.float64)
    if factor <= 1:
        return v
    nx, ny = v.shape
    px, py = -nx % factor, -ny % factor
    if px or py:
        v = np.pad(v, ((0, px), (0, py)), constant_values=np.nan)
    b = v.reshape(v.shape[0] // factor, factor, v.shape[1] // factor, factor)
    cnt = np.isfinite(b).sum(axis=(1, 3))
    s = np.nansum(b, axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
