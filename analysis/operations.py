"""Operations and safety of a run as pure functions over arrays (spec metrics.md §4).

Mode samples are (n, N) integer :class:`~swarmcity.modes.Mode` values taken at every sensing
instant; positions are metres, durations seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmcity.modes import Mode

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "SeparationStats",
    "airborne_drones",
    "battery_swaps",
    "detections_per_drone",
    "log_separation",
    "mode_durations_s",
    "queue_waits_s",
    "separation",
]


def detections_per_drone(detection_drone: IntArray, n_drones: int) -> IntArray:
    """(N,) number of detections made by each drone, from the (K,) drone index of each one."""
    return np.bincount(np.asarray(detection_drone, dtype=np.int64), minlength=n_drones)[:n_drones]


def mode_durations_s(modes: NDArray[np.int8], dt_s: float) -> dict[str, FloatArray]:
    """Time spent in each mode per drone: {mode name: (N,) seconds}, from (n, N) mode samples
    taken every ``dt_s`` seconds (each sample stands for ``dt_s``)."""
    m = np.asarray(modes)
    return {mode.name: (m == mode).sum(axis=0) * float(dt_s) for mode in Mode}


def battery_swaps(modes: NDArray[np.int8]) -> IntArray:
    """(N,) number of battery exchanges: entries into LANDED from another mode, (n, N) samples.

    A drone landed at the first sample is not counted (it has not exchanged yet)."""
    m = np.asarray(modes)
    if len(m) < 2:
        return np.zeros(m.shape[1] if m.ndim == 2 else 0, dtype=np.int64)
    landed = m == Mode.LANDED
    return (landed[1:] & ~landed[:-1]).sum(axis=0).astype(np.int64)


def queue_waits_s(modes: NDArray[np.int8], dt_s: float) -> FloatArray:
    """Durations, seconds, of every complete-or-ongoing QUEUED episode of every drone."""
    q = np.asarray(modes) == Mode.QUEUED
    if q.size == 0:
        return np.zeros(0)
    pad = np.zeros((1, q.shape[1]), dtype=bool)
    d = np.diff(np.vstack([pad, q, pad]).astype(np.int8), axis=0)  # (n+1, N)
    starts = np.argwhere(d.T == 1)
    ends = np.argwhere(d.T == -1)
    # argwhere on the transpose sorts by drone then time: starts and ends pair up in order.
    return (ends[:, 1] - starts[:, 1]) * float(dt_s)


@dataclass(frozen=True)
class SeparationStats:
    """Pairwise separation of the airborne drones (metrics.md §4).

    Attributes:
        min_distance_m: minimum true distance over all airborne pairs and instants (inf if none).
        violations: pair-instants closer than R_s.
        collisions: pair-instants closer than 1 m.
        min_distance_series_m: (n,) minimum distance at each instant (inf with < 2 airborne).
        instants_under_safety: sampled instants with some pair closer than R_s.
        instants_under_collision: sampled instants with some pair closer than 1 m.
        time_under_safety_s: time with some pair closer than R_s, s: instants_under_safety
            times the sampling interval (NaN when it was not given).
    """

    min_distance_m: float
    violations: int
    collisions: int
    min_distance_series_m: FloatArray
    instants_under_safety: int = 0
    instants_under_collision: int = 0
    time_under_safety_s: float = float("nan")


def separation(
    positions_m: FloatArray,
    airborne: BoolArray,
    safety_radius_m: float,
    collision_m: float = 1.0,
    chunk: int = 4096,
    sample_s: float | None = None,
) -> SeparationStats:
    """Separation statistics from (n, N, 2 or 3) true positions and (n, N) airborne flags,
    sampled every ``sample_s`` seconds (for the time under R_s; None: NaN)."""
    pos = np.asarray(positions_m, dtype=np.float64)
    air = np.asarray(airborne, dtype=bool)
    n, nd = air.shape
    iu, ju = np.triu_indices(nd, k=1)
    series = np.full(n, np.inf)
    viol = coll = 0
    for a in range(0, n, chunk):
        p = pos[a : a + chunk]
        ok = air[a : a + chunk][:, iu] & air[a : a + chunk][:, ju]
        d = np.linalg.norm(p[:, iu] - p[:, ju], axis=-1)
        d = np.where(ok, d, np.inf)
        if d.shape[1]:
            series[a : a + chunk] = d.min(axis=1)
        viol += int((d < safety_radius_m).sum())
        coll += int((d < collision_m).sum())
    under_s = int((series < safety_radius_m).sum())
    under_c = int((series < collision_m).sum())
    t_under = float("nan") if sample_s is None else under_s * float(sample_s)
    return SeparationStats(
        float(series.min(initial=np.inf)), viol, coll, series, under_s, under_c, t_under
    )


def airborne_drones(mode: NDArray[np.int8], positions_m: FloatArray) -> BoolArray:
    """(n, N) drones airborne at each sampled instant (metrics.md §4): a known mode other
    than LANDED and LOST, and a finite logged position; (n,) modes, (n, N, 2|3) positions."""
    m = np.asarray(mode)
    xy = np.asarray(positions_m, dtype=np.float64)
    return (m >= 0) & (m != Mode.LANDED) & (m != Mode.LOST) & np.isfinite(xy).all(-1)


def log_separation(
    mode: NDArray[np.int8], positions_m: FloatArray, safety_radius_m: float, sample_s: float
) -> SeparationStats:
    """:func:`separation` of a log's (n, N) modes and (n, N, 2|3) true positions sampled every
    ``sample_s`` s (the sensing instants), airborne as :func:`airborne_drones` (non-finite
    positions of drones not airborne are never compared)."""
    air = airborne_drones(mode, positions_m)
    xy = np.where(np.isfinite(positions_m), positions_m, -1e9)
    return separation(xy, air, safety_radius_m, sample_s=sample_s)
