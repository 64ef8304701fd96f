"""Drone operating modes (spec algorithm.md §9-§10, metrics.md §0).

Owned by the swarm engineer; imported by battery.py, swarm.py, the bridge and the analysis.
Stored as ``int8`` arrays of shape (N,).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = [
    "AIRBORNE_SENSING",
    "LANDED",
    "LOST",
    "QUEUED",
    "RETURN",
    "SURVEY",
    "TAKEOFF",
    "Mode",
    "is_sensing",
]


class Mode(IntEnum):
    """Mode of one drone (int8 codes, stable: they are written to logs)."""

    SURVEY = 0  #: airborne, sensing, deciding goal cells
    RETURN = 1  #: airborne, flying back to a base to exchange its battery (sensing on)
    QUEUED = 2  #: airborne, waiting near a base for a free landing slot (sensing on)
    LANDED = 3  #: on the ground at a base (battery exchange), not sensing
    TAKEOFF = 4  #: climbing from a base after an exchange, not sensing
    LOST = 5  #: failed / removed from the swarm (fault), not sensing


#: The codes as plain ints, for hot paths: comparing an array with an IntEnum member makes numpy
#: look up attributes on the enum class, which goes through ``EnumType.__getattr__`` (a Python
#: call) in CPython 3.11. Same values, same results.
SURVEY, RETURN, QUEUED, LANDED, TAKEOFF, LOST = (int(m) for m in Mode)

#: Modes in which a drone is airborne with sensing on (metrics.md §0).
AIRBORNE_SENSING: tuple[Mode, ...] = (Mode.SURVEY, Mode.RETURN, Mode.QUEUED)


def is_sensing(mode: np.ndarray) -> np.ndarray:
    """(N,) bool: airborne with sensing on, for an (N,) int8 mode array."""
    m = np.asarray(mode)
    return (m == SURVEY) | (m == RETURN) | (m == QUEUED)
