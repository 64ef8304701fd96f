"""Per-instant variable-length data stored CSR-like (the arrays the offline metrics take).

Object ids present at each sensing instant, detections, the cells seen at each instant, ...: row
``i`` of a :class:`Ragged` is ``values[offsets[i]:offsets[i+1]]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["Ragged"]


@dataclass(frozen=True)
class Ragged:
    """Variable-length rows: row ``i`` is ``values[offsets[i]:offsets[i + 1]]``.

    Attributes:
        offsets: (n_rows + 1,) int64, non-decreasing, ``offsets[0] == 0``.
        values: (offsets[-1], ...) any dtype (ids: int64; positions: float64 (n, 2)).
    """

    offsets: IntArray
    values: np.ndarray

    @classmethod
    def from_rows(
        cls, rows: Sequence[np.ndarray], dtype: type = np.int64, width: int = 0
    ) -> Ragged:
        """Build from a list of per-row arrays; ``width`` > 0 gives values of shape (n, width)."""
        lengths = np.array([len(r) for r in rows], dtype=np.int64)
        offsets = np.zeros(len(rows) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        shape: tuple[int, ...] = (0, width) if width else (0,)
        nonempty = [
            np.asarray(r, dtype=dtype).reshape((-1, width) if width else (-1,)) for r in rows
        ]
        values = np.concatenate(nonempty) if nonempty else np.zeros(shape, dtype=dtype)
        return cls(offsets, values)

    @property
    def n_rows(self) -> int:
        """Number of rows (instants)."""
        return len(self.offsets) - 1

    def row(self, i: int) -> np.ndarray:
        """Values of row ``i``."""
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def row_index(self) -> IntArray:
        """(n_total,) row index of each value."""
        return np.repeat(np.arange(self.n_rows, dtype=np.int64), np.diff(self.offsets))

    def select_rows(self, keep: BoolArray) -> Ragged:
        """The rows where ``keep`` (n_rows,) is True, in order."""
        keep = np.asarray(keep, dtype=bool)
        lengths = np.diff(self.offsets)[keep]
        offsets = np.zeros(len(lengths) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        return Ragged(offsets, self.values[np.repeat(keep, np.diff(self.offsets))])
