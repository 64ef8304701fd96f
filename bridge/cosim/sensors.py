"""The drones' sensors: the downward camera and the environmental probes.

Camera (excerpt §10.1.1; spec algorithm.md §4.2): every car and pedestrian within the footprint
radius R_f (10 m at 20 m altitude) of an airborne, sensing drone's true ground point is detected,
each with probability ``p_det`` (independently per drone, object and instant). A drone reports
the object's offset from its own true position; the swarm adds that offset to its position
estimate when it places the detection in its maps.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    obj = np.asarray(obj_xy_m, dtype=np.float64).reshape(-1, 2)
    idx = np.flatnonzero(sensing)
    if len(idx) == 0 or len(obj) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return CameraHits(empty, empty)
    d = drone_xy_m[idx, None, :] - obj[None, :, :]  # (n_sensing, M, 2)
    inside = np.einsum("ijk,ijk->ij", d, d) <= radius_m * radius_m
    if p_det < 1.0:
        inside &= rng.random(inside.shape) < p_det
    di, oj = np.nonzero(inside)
    return CameraHits(idx[di].astype(np.int64), oj.astype(np.int64))
