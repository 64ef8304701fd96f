"""Named records of scalars for the numba kernels: one numpy structured record per run, read
in the kernels by field name (``k = consts[0]; k.r_s_m``) instead of long positional lists.

``make_record(dtype, **fields)`` builds the (1,) array of ``dtype`` with every field given by
name (a missing or unknown field is a ``TypeError`` naming it). The record types are declared
beside the kernels that read them (``ticks.TICK_RECORD``, ``forces.PAIR_RECORD``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["make_record"]


def make_record(dtype: np.dtype, **fields: float | bool) -> NDArray[np.void]:
    """A (1,) array of the structured ``dtype`` with every field set by name."""
    names = set(dtype.names or ())
    missing = names - set(fields)
    extra = set(fields) - names
    if missing or extra:
        raise TypeError(f"record fields: missing {sorted(missing)}, unknown {sorted(extra)}")
    return np.array([tuple(fields[name] for name in dtype.names)], dtype=dtype)
