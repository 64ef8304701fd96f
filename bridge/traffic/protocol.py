"""The traffic-source protocol: what the tick loop needs from SUMO or from a replay.

Cars never react to drones (one-way coupling), so a replay of a recorded run gives the swarm
exactly the traffic of the live run. Both implementations return :class:`TrafficFrame` records in
the world frame of the city (metres, origin at the lower-left corner of the network boundary).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class TrafficFrame:
    """The objects in the city at one instant.

    Attributes:
        t_s: simulated time, seconds.
        vehicle_ids: (n,) vehicle ids (str).
        vehicle_xy_m: (n, 2) float64 positions, world frame, metres.
        vehicle_type: (n,) vehicle type ids (str).
        vehicle_colour: (n, 3) uint8 RGB colours.
        vehicle_nox_mg_s: (n,) float64 NOx emission rate of each vehicle, mg/s (0 if unknown).
        person_ids: (m,) ids of persons that are walking (not riding).
        person_xy_m: (m, 2) float64 positions, metres.
        teleports: number of vehicles that started teleporting since the previous frame.
    """

    t_s: float
    vehicle_ids: tuple[str, ...] = ()
    vehicle_xy_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    vehicle_type: tuple[str, ...] = ()
    vehicle_colour: NDArray[np.uint8] = field(
        default_factory=lambda: np.zeros((0, 3), dtype=np.uint8)
    )
    vehicle_nox_mg_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    person_ids: tuple[str, ...] = ()
    person_xy_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    teleports: int = 0

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicle_ids)

    @property
    def n_persons(self) -> int:
        return len(self.person_ids)


@runtime_checkable
class TrafficSource(Protocol):
    """A source of traffic frames at increasing simulated times.

    ``advance(t_s)`` moves the source to time ``t_s`` (a multiple of its step, never backwards)
    and returns the frame there. ``close()`` releases the source (stops SUMO); it is idempotent.
    """

    step_s: float

    def advance(self, t_s: float) -> TrafficFrame: ...

    def close(self) -> None: ...
