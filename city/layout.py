"""The SwarmCity layout in code: streets, districts, facilities and default bases.

Designed on an 800 m x 800 m box (world frame, metres, origin lower-left) and scaled to
``size_m``. A nine-patch around four arterials (x = 300, 500 and y = 300, 500; 2 lanes each way,
traffic lights where they cross) and a perimeter road::

    y 500-800 | residential_north | park (footpaths only) | stadium
    y 300-500 | station           | centre (50 m grid,    | airport
              |                   |  signalised)          |
    y   0-300 | residential_south | industrial estate (large blocks)  |

Local streets have 1 lane each way. Every car street gets sidewalks; crossings and walking
areas are guessed by netconvert so pedestrians can walk everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

StreetKind = Literal["arterial", "local", "footway"]

#: Spec default base positions on the 800 m box (algorithm.md §1), metres.
SPEC_BASES_800: tuple[tuple[float, float], ...] = (
    (200.0, 200.0),
    (600.0, 200.0),
    (200.0, 600.0),
    (600.0, 600.0),
    (400.0, 400.0),
)

_DESIGN_M = 800.0
_P = 15.0  # perimeter road inset from the box edge, metres (design frame)


@dataclass(frozen=True)
class Street:
    """An axis-aligned straight street from (x0, y0) to (x1, y1), metres, of one kind."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float
    kind: StreetKind


@dataclass(frozen=True)
class Layout:
    """A city layout.

    Attributes:
        size_m: side of the square box, metres.
        streets: axis-aligned streets (crossings become junctions).
        districts: name -> (K, 2) polygon vertices, metres; codes follow the order of the dict.
        buildings: name -> (K, 2) polygons of large buildings (no bases, not open ground).
        plazas: name -> (K, 2) polygons of pedestrian plazas (part of the pedestrian mask).
        signalised: (K, 2) polygons inside which every street junction gets a traffic light.
        default_bases: (B, 2) nominal base positions, metres (nudged to open ground later).
    """

    size_m: float
    streets: tuple[Street, ...]
    districts: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    buildings: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    plazas: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    signalised: tuple[NDArray[np.float64], ...] = ()
    default_bases: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))


def rect(x0: float, y0: float, x1: float, y1: float) -> NDArray[np.float64]:
    """Rectangle polygon (4, 2), counter-clockwise, metres."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _streets_800() -> list[Street]:
    s: list[Street] = []
    lo, hi = _P, _DESIGN_M - _P

    def add(name: str, x0: float, y0: float, x1: float, y1: float, kind: StreetKind) -> None:
        s.append(Street(name, x0, y0, x1, y1, kind))

    # Arterials (full length) and perimeter road.
    for x in (300.0, 500.0):
        add(f"av{int(x)}", x, lo, x, hi, "arterial")
    for y in (300.0, 500.0):
        add(f"ah{int(y)}", lo, y, hi, y, "arterial")
    add("ps", lo, lo, hi, lo, "local")
    add("pn", lo, hi, hi, hi, "local")
    add("pw", lo, lo, lo, hi, "local")
    add("pe", hi, lo, hi, hi, "local")
    # Centre: dense 50 m grid.
    for v in (350.0, 400.0, 450.0):
        add(f"cv{int(v)}", v, 300.0, v, 500.0, "local")
        add(f"ch{int(v)}", 300.0, v, 500.0, v, "local")
    # Residential neighbourhoods: ~70 m blocks.
    for v in (85.0, 155.0, 225.0):
        add(f"rnv{int(v)}", v, 500.0, v, hi, "local")
        add(f"rsv{int(v)}", v, lo, v, 300.0, "local")
    for y in (570.0, 640.0, 710.0):
        add(f"rnh{int(y)}", lo, y, 300.0, y, "local")
    for y in (85.0, 155.0, 225.0):
        add(f"rsh{int(y)}", lo, y, 300.0, y, "local")
    # Station district: station road and two access streets.
    add("sth400", lo, 400.0, 300.0, 400.0, "local")
    add("stv100", 100.0, 300.0, 100.0, 400.0, "local")
    add("stv210", 210.0, 300.0, 210.0, 400.0, "local")
    # Airport: access road.
    add("aph400", 500.0, 400.0, hi, 400.0, "local")
    # Stadium: ring road around the stadium.
    add("sdv550", 550.0, 500.0, 550.0, hi, "local")
    add("sdv750", 750.0, 500.0, 750.0, hi, "local")
    add("sdh550", 500.0, 550.0, hi, 550.0, "local")
    add("sdh750", 500.0, 750.0, hi, 750.0, "local")
    # Industrial estate: large blocks.
    add("inv650", 650.0, lo, 650.0, 300.0, "local")
    add("inv400", 400.0, lo, 400.0, 300.0, "local")
    add("inh150", 300.0, 150.0, hi, 150.0, "local")
    # Park: footpaths only, no car roads through it.
    add("pkv400", 400.0, 500.0, 400.0, hi, "footway")
    add("pkh640", 300.0, 640.0, 500.0, 640.0, "footway")
    return s


def swarmcity_layout(size_m: float = 800.0) -> Layout:
    """The SwarmCity layout scaled to a ``size_m`` square box (design frame is 800 m)."""
    k = size_m / _DESIGN_M
    streets = tuple(
        Street(st.name, st.x0 * k, st.y0 * k, st.x1 * k, st.y1 * k, st.kind)
        for st in _streets_800()
    )
    d = {
        "centre": rect(300, 300, 500, 500),
        "residential_north": rect(0, 500, 300, 800),
        "residential_south": rect(0, 0, 300, 300),
        "industrial": rect(300, 0, 800, 300),
        "park": rect(300, 500, 500, 800),
        "station": rect(0, 300, 300, 500),
        "airport": rect(500, 300, 800, 500),
        "stadium": rect(500, 500, 800, 800),
    }
    buildings = {
        "station_hall": rect(40, 440, 260, 485),
        "airport_terminal": rect(560, 430, 740, 485),
        "stadium_stands": rect(575, 575, 725, 725),
    }
    plazas = {
        "station_square": rect(40, 410, 260, 438),
        "stadium_forecourt": rect(560, 560, 740, 573),
        "central_square": rect(408, 408, 442, 442),
    }
    signalised = (rect(295, 295, 505, 505),)
    return Layout(
        size_m=size_m,
        streets=streets,
        districts={n: p * k for n, p in d.items()},
        buildings={n: p * k for n, p in buildings.items()},
        plazas={n: p * k for n, p in plazas.items()},
        signalised=tuple(p * k for p in signalised),
        default_bases=np.asarray(SPEC_BASES_800, dtype=np.float64) * k,
    )


def spec_bases(width_m: float, height_m: float, n: int = 5) -> NDArray[np.float64]:
    """Spec default bases (algorithm.md §1) scaled to a ``width_m x height_m`` box: (n, 2).

    For ``n != 5`` the bases are spread on a near-square lattice over the box.
    """
    if n == 5:
        return np.asarray(SPEC_BASES_800) / _DESIGN_M * np.array([width_m, height_m])
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    i = np.arange(n)
    fx = (i % cols + 0.5) / cols
    fy = (i // cols + 0.5) / rows
    return np.stack([fx * width_m, fy * height_m], axis=1)
