"""The drones' sensors: the downward camera and the environmental probes.

Camera (excerpt §10.1.1; spec algorithm.md §4.2): every car and pedestrian within the footprint
radius R_f (10 m at 20 m altitude) of an airborne, sensing drone's true ground point is detected,
each with probability ``p_det`` (independently per drone, object and instant). A drone reports
the object's offset from its own true position; the swarm adds that offset to its position
estimate when it places the detection in its maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

KIND_CAR = 0
KIND_PEDESTRIAN = 1
KIND_NAMES = ("car", "pedestrian")


@dataclass(frozen=True)
class CameraHits:
    """Detections of one kind of object at one sensing instant.

    Attributes:
        drone: (K,) int64 index of the detecting drone.
        obj: (K,) int64 index of the object in the frame's arrays.
    """

    drone: NDArray[np.int64]
    obj: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.drone)


def camera_hits(
    drone_xy_m: NDArray[np.float64],
    sensing: NDArray[np.bool_],
    obj_xy_m: NDArray[np.float64],
    radius_m: float,
    p_det: float,
    rng: np.random.Generator,
) -> CameraHits:
    """All (drone, object) pairs with the object inside the drone's footprint, thinned by p_det.

    Args:
        drone_xy_m: (N, 2) true ground points of the drones, metres.
        sensing: (N,) which drones are airborne with sensing on.
        obj_xy_m: (M, 2) object positions, metres.
        radius_m: footprint radius R_f, metres (inclusive).
        p_det: detection probability in [0, 1].
        rng: the detection stream; drawn from only when ``p_det < 1`` so that the default run
            uses no randomness here.

    Returns:
        Pairs sorted by drone, then object index.
    """
    obj = np.ascontiguousarray(obj_xy_m, dtype=np.float64).reshape(-1, 2)
    idx = np.flatnonzero(sensing)
    if len(idx) == 0 or len(obj) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return CameraHits(empty, empty)
    pts = np.ascontiguousarray(drone_xy_m[idx], dtype=np.float64)
    # one uniform draw per (sensing drone, object), row-major, only when p_det < 1
    u = rng.random((len(idx), len(obj))) if p_det < 1.0 else _NO_DRAWS
    n = _hits_nb(pts, obj, radius_m * radius_m, u, p_det, None)
    di = np.empty(n, dtype=np.int64)
    oj = np.empty(n, dtype=np.int64)
    _hits_nb(pts, obj, radius_m * radius_m, u, p_det, (di, oj))
    return CameraHits(idx[di], oj)


_NO_DRAWS = np.zeros((0, 0))


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _hits_nb(
    pts: NDArray[np.float64],
    obj: NDArray[np.float64],
    r2: float,
    u: NDArray[np.float64],
    p_det: float,
    out: tuple[NDArray[np.int64], NDArray[np.int64]] | None,
) -> int:
    """The footprint test of :func:`camera_hits`: pairs (i, j), drone i of ``pts`` (n, 2),
    object j of ``obj`` (M, 2), with (dx^2 + dy^2) <= r2 and, if ``u`` (n, M) is given,
    u[i, j] < p_det; in order of i, then j. Counts them, and writes them into ``out`` (two
    arrays of that count) when given."""
    draws = u.shape[0] > 0
    n = 0
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        for j in range(obj.shape[0]):
            dx = x - obj[j, 0]
            dy = y - obj[j, 1]
            if dx * dx + dy * dy <= r2 and (not draws or u[i, j] < p_det):
                if out is not None:
                    out[0][n] = i
                    out[1][n] = j
                n += 1
    return n
