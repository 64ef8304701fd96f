"""Whether a run went wrong: the warnings of the run summary and of ``swarmcity report``.

One set of rules (:func:`run_warnings`) over one set of figures (:class:`RunHealth`); the run
fills the figures as it goes (``bridge.cosim.sim``), the report from the log
(:func:`analysis.report.compute_report`). The rules:

- **drones stay local**: the swarm observed less than :data:`LOCAL_FRACTION` of the road area it
  could have observed (``min(1, N 2 R_f V_n T_sensing / A_road)``, the area its footprints
  could sweep in the time they were sensing, against the road area; judged once its drones
  flew :data:`SPREAD_MIN_PATH_M` on average while sensing), or a drone that flew at
  least :data:`SPREAD_MIN_PATH_M` while sensing (V_n times its sensing time) stayed within
  :data:`SPREAD_M` (RMS distance of its positions from their mean) of one spot: it circled one
  patch;
- **near collisions**: a pair of airborne drones came under 1 m at a sampled instant;
- **teleports**: SUMO teleported more than :data:`TELEPORTS_PER_H` vehicles per hour (at least
  that many in a shorter run): the demand jams (too many cars for the network, or a route file
  whose routes block each other).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "LOCAL_FRACTION",
    "SPREAD_M",
    "SPREAD_MIN_PATH_M",
    "TELEPORTS_PER_H",
    "HealthTracker",
    "RunHealth",
    "coverable_fraction",
    "run_warnings",
]

#: A swarm that observed less than this fraction of the road area it could cover stayed local
#: (issue 16's target: half of the road area in an hour, when the footprints could sweep it all;
#: the default swarm observes 0.93 of SwarmCity's roads in 600 s, a random walk 0.32).
LOCAL_FRACTION = 0.5
#: A drone whose positions stay within this RMS distance of their mean, m (three search cells
#: of 16 m), circled one patch ...
SPREAD_M = 48.0
#: ... when it flew at least this far while sensing, m (5 min at 5 m/s).
SPREAD_MIN_PATH_M = 1500.0
#: More teleports per hour than this say the demand jams.
TELEPORTS_PER_H = 5.0


@dataclass(frozen=True)
class RunHealth:
    """The figures the warnings read.

    Attributes:
        duration_s: simulated time covered, s.
        road_observed_fraction: fraction of the road fine cells ever inside a sensing
            footprint (NaN without roads).
        coverable_fraction: what the swarm could have observed, :func:`coverable_fraction`.
        drone_spread_m: (N,) per drone, RMS distance of its sensing positions from their mean, m
            (NaN for a drone that never sensed).
        drone_sensing_s: (N,) per drone, time spent sensing, s.
        speed_m_s: nominal speed V_n, m/s.
        min_separation_m: closest approach of two airborne drones at a sampled instant, m.
        pairs_under_1m: pair-instants (sampled) with two airborne drones under 1 m.
        teleports: vehicles SUMO teleported, or None when unknown (an older log).
    """

    duration_s: float
    road_observed_fraction: float
    coverable_fraction: float
    drone_spread_m: tuple[float, ...]
    drone_sensing_s: tuple[float, ...]
    speed_m_s: float
    min_separation_m: float
    pairs_under_1m: int
    teleports: int | None


def coverable_fraction(
    sensing_s: float, footprint_radius_m: float, speed_m_s: float, road_area_m2: float
) -> float:
    """min(1, 2 R_f V_n T / A_road): the road fraction that ``sensing_s`` drone-seconds of
    footprint sweeping could observe at most (NaN without road area)."""
    if road_area_m2 <= 0:
        return math.nan
    return min(1.0, 2.0 * footprint_radius_m * speed_m_s * sensing_s / road_area_m2)


def run_warnings(h: RunHealth) -> list[str]:
    """The warnings of a run (module docstring), each one line of plain text; [] if all is well."""
    out: list[str] = []
    obs, cov = h.road_observed_fraction, h.coverable_fraction
    flown_m = h.speed_m_s * float(np.mean(h.drone_sensing_s)) if h.drone_sensing_s else 0.0
    long_enough = flown_m >= SPREAD_MIN_PATH_M
    if long_enough and math.isfinite(obs) and math.isfinite(cov) and obs < LOCAL_FRACTION * cov:
        out.append(
            f"drones stayed local: {100 * obs:.1f} % of the road area was ever observed, where "
            f"the swarm's footprints could have swept {100 * cov:.0f} % of it (check the bases' "
            "places and the far-field radius swarm.behaviours.r_ff_m)"
        )
    stuck = [
        (i, s)
        for i, (s, t) in enumerate(zip(h.drone_spread_m, h.drone_sensing_s, strict=True))
        if t * h.speed_m_s >= SPREAD_MIN_PATH_M and math.isfinite(s) and s < SPREAD_M
    ]
    if stuck:
        which = ", ".join(f"{i} ({s:.0f} m)" for i, s in stuck)
        out.append(
            f"{len(stuck)} drone(s) circled one patch (RMS distance from their mean position "
            f"under {SPREAD_M:.0f} m after flying >= {SPREAD_MIN_PATH_M:.0f} m): {which}"
        )
    if h.pairs_under_1m > 0:
        out.append(
            f"near collisions: {h.pairs_under_1m} sampled instant(s) with a pair of airborne "
            f"drones under 1 m (closest {h.min_separation_m:.2f} m)"
        )
    if h.teleports is not None and h.duration_s > 0:
        allowed = TELEPORTS_PER_H * max(1.0, h.duration_s / 3600.0)
        if h.teleports > allowed:
            rate = h.teleports / (h.duration_s / 3600.0)
            out.append(
                f"SUMO teleported {h.teleports} vehicles ({rate:.0f} per hour): the demand "
                "probably jams (fewer cars, traffic.cars, or a route file whose routes do "
                "not block each other)"
            )
    return out


class HealthTracker:
    """Accumulates the figures of :class:`RunHealth` instant by instant (the run as it goes,
    the report over the log's instants: the same arithmetic).

    Args:
        road: (nx, ny) bool road fine cells (the cells of the flat indices given to
            :meth:`observe`); cell_m: their side, m.
        n_drones: N.
        footprint_radius_m, speed_m_s: R_f and V_n (for :func:`coverable_fraction`).
    """

    def __init__(
        self,
        road: NDArray[np.bool_],
        cell_m: float,
        n_drones: int,
        footprint_radius_m: float,
        speed_m_s: float,
    ) -> None:
        self._road = np.asarray(road, dtype=bool).reshape(-1)
        self._seen = np.zeros(self._road.shape, dtype=bool)
        self._cell_m2 = float(cell_m) ** 2
        self._r_f = float(footprint_radius_m)
        self._v = float(speed_m_s)
        self._sum = np.zeros((n_drones, 2))
        self._sq = np.zeros(n_drones)
        self._n = np.zeros(n_drones)
        self._sensing_s = np.zeros(n_drones)
        self._iu, self._ju = np.triu_indices(n_drones, k=1)
        self.min_separation_m = math.inf
        self.pairs_under_1m = 0

    def observe(
        self,
        xy_m: NDArray[np.float64],
        sensing: NDArray[np.bool_],
        airborne: NDArray[np.bool_],
        seen_cells: NDArray[np.int64],
        dt_s: float,
    ) -> None:
        """One sampled instant: true positions (N, 2) m, sensing and airborne flags (N,), the
        flat fine cells in the sensing footprints, the time to the next instant, s."""
        self._seen[seen_cells] = True
        s = np.asarray(sensing, dtype=bool) & np.isfinite(xy_m).all(axis=1)
        p = np.where(s[:, None], xy_m, 0.0)
        self._sum += p
        self._sq += np.where(s, np.sum(p * p, axis=1), 0.0)
        self._n += s
        self._sensing_s += s * dt_s
        air = np.asarray(airborne, dtype=bool) & np.isfinite(xy_m).all(axis=1)
        ok = air[self._iu] & air[self._ju]
        if ok.any():
            d = np.linalg.norm(xy_m[self._iu[ok]] - xy_m[self._ju[ok]], axis=1)
            self.min_separation_m = min(self.min_separation_m, float(d.min()))
            self.pairs_under_1m += int((d < 1.0).sum())

    def health(self, duration_s: float, teleports: int | None) -> RunHealth:
        """The figures so far."""
        n_road = int(self._road.sum())
        obs = float((self._seen & self._road).sum()) / n_road if n_road else math.nan
        cov = coverable_fraction(
            float(self._sensing_s.sum()), self._r_f, self._v, n_road * self._cell_m2
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._sum / self._n[:, None]
            var = self._sq / self._n - np.sum(mean * mean, axis=1)
        spread = np.where(self._n > 0, np.sqrt(np.maximum(var, 0.0)), np.nan)
        return RunHealth(
            duration_s=float(duration_s),
            road_observed_fraction=obs,
            coverable_fraction=cov,
            drone_spread_m=tuple(float(v) for v in spread),
            drone_sensing_s=tuple(float(v) for v in self._sensing_s),
            speed_m_s=self._v,
            min_separation_m=self.min_separation_m,
            pairs_under_1m=self.pairs_under_1m,
            teleports=teleports,
        )
