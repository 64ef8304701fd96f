"""The static world of a run and the detections of one sensing instant (plain arrays)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.grid import SearchGrid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["Detections", "World"]


@dataclass(frozen=True, eq=False)
class World:
    """Static world of a run: grid, task masks (nx, ny) bool, bases (B, 2) metres."""

    grid: SearchGrid
    road: BoolArray
    ped: BoolArray
    bases_xy_m: FloatArray

    @classmethod
    def plain(cls, grid: SearchGrid, bases_xy_m: FloatArray) -> World:
        """A world without roads or pedestrian areas."""
        z = np.zeros(grid.fine.shape, dtype=bool)
        return cls(grid, z, z.copy(), np.asarray(bases_xy_m, dtype=np.float64).reshape(-1, 2))


@dataclass(frozen=True)
class Detections:
    """Detections of one sensing instant: drone (K,) int64, kind (K,) int8 (0 car, 1 pedestrian),
    rel_xy_m (K, 2) offset of the object from the drone's TRUE ground point, m."""

    drone: IntArray
    kind: NDArray[np.int8]
    rel_xy_m: FloatArray

    @classmethod
    def empty(cls) -> Detections:
        """No detections."""
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros((0, 2)))
