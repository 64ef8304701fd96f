"""The Foxglove messages of a log: ``foxglove.Grid`` for maps and fields (and back), and the
``/swarm/scene`` ``foxglove.SceneUpdate`` of the drones and bases (protobuf, the well-known
schemas of ``foxglove_schemas_protobuf``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import NDArray

from bridge.log.jsonrecord import ArrayRecord
from bridge.log.names import DEFAULT_MODE_NAMES, FRAME_ID, log_time_ns
from bridge.log.records import SwarmState
from swarmcity.grid import GridGeometry

# --- grids ------------------------------------------------------------------------------------

_GRID_TYPES = {
    "uint8": (PackedElementField.UINT8, np.dtype("u1")),
    "uint16": (PackedElementField.UINT16, np.dtype("<u2")),
    "float32": (PackedElementField.FLOAT32, np.dtype("<f4")),
}
_GRID_TYPE_NAMES = {v[0]: k for k, v in _GRID_TYPES.items()}


@dataclass(frozen=True, eq=False)
class GridSnapshot(ArrayRecord):
    """A 2-D field on a regular grid at one instant (maps, truth fields, final maps).

    Attributes:
        t_s: simulated time, s.
        topic: the topic it is logged on (``/maps/traffic/L1``, ``/truth/environment/...``).
        geometry: grid geometry (origin, cell side in m, shape (nx, ny)).
        values: (nx, ny) values indexed [ix, iy]; float64 after a quantised round trip (within
            ``scale/2`` of the written values, NaN kept), float32 for ``/maps/final/...``.
    """

    t_s: float
    topic: str
    geometry: GridGeometry
    values: NDArray[np.floating[Any]]


def stamp(t_s: float) -> Timestamp:
    """The protobuf Timestamp of simulated time ``t_s`` (s)."""
    ns = log_time_ns(t_s)
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def grid_message(t_s: float, geometry: GridGeometry, codes: NDArray[Any], dtype: str) -> Grid:
    """A foxglove.Grid of ``codes`` (nx, ny) already in ``dtype`` (uint8 | uint16 | float32)."""
    ftype, np_dtype = _GRID_TYPES[dtype]
    nx, _ny = codes.shape
    g = Grid(
        timestamp=stamp(t_s),
        frame_id=FRAME_ID,
        column_count=nx,
        row_stride=nx * np_dtype.itemsize,
        cell_stride=np_dtype.itemsize,
        data=np.ascontiguousarray(codes.T, dtype=np_dtype).tobytes(),
    )
    g.pose.position.x, g.pose.position.y = float(geometry.origin_m[0]), float(geometry.origin_m[1])
    g.pose.orientation.w = 1.0
    g.cell_size.x = g.cell_size.y = float(geometry.cell_m)
    g.fields.append(PackedElementField(name="value", offset=0, type=ftype))
    return g


def grid_from_message(g: Grid) -> tuple[GridGeometry, NDArray[Any], str]:
    """(geometry, (nx, ny) array in the stored dtype, dtype name) of a foxglove.Grid."""
    dtype = _GRID_TYPE_NAMES[g.fields[0].type]
    np_dtype = _GRID_TYPES[dtype][1]
    nx = g.column_count
    ny = len(g.data) // g.row_stride
    arr = np.frombuffer(g.data, dtype=np_dtype).reshape(ny, nx).T.astype(np_dtype.newbyteorder("="))
    geo = GridGeometry(
        origin_m=(g.pose.position.x, g.pose.position.y), cell_m=g.cell_size.x, shape=(nx, ny)
    )
    return geo, arr, dtype


# --- /swarm/scene -----------------------------------------------------------------------------

#: RGBA (0-1) per mode index, cycled.
MODE_COLOURS: tuple[tuple[float, float, float, float], ...] = (
    (0.12, 0.47, 0.71, 1.0),  # SURVEY blue
    (1.00, 0.50, 0.05, 1.0),  # RETURN orange
    (0.84, 0.75, 0.10, 1.0),  # QUEUED yellow
    (0.17, 0.63, 0.17, 1.0),  # LANDED green
    (0.58, 0.40, 0.74, 1.0),  # TAKEOFF purple
    (0.84, 0.15, 0.16, 1.0),  # LOST red
    (0.50, 0.50, 0.50, 1.0),
)


def _pose(x: float, y: float, z: float) -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = x, y, z
    p.orientation.w = 1.0
    return p


def scene_update(
    state: SwarmState,
    bases_xy_m: Any,
    *,
    footprint_radius_m: float = 10.0,
    altitude_m: float = 20.0,
    mode_names: Sequence[str] = DEFAULT_MODE_NAMES,
) -> SceneUpdate:
    """The ``/swarm/scene`` SceneUpdate of a swarm state.

    One entity per drone (``drone/<id>``: sphere at the flight altitude coloured by mode, a flat
    translucent cylinder of radius ``footprint_radius_m`` on the ground, an id label) and one per
    base (``base/<b>``: a 4 m cube). Entities are replaced by id at each update.
    """
    when = stamp(state.t_s)
    up = SceneUpdate()
    xy = np.asarray(state.xy_m, dtype=np.float64).reshape(-1, 2)
    ids = np.asarray(state.drone_id).tolist()
    modes = np.asarray(state.mode).tolist()
    d = 2.0 * footprint_radius_m
    for i, (did, mode) in enumerate(zip(ids, modes, strict=True)):
        x, y = float(xy[i, 0]), float(xy[i, 1])
        r, g, b, a = MODE_COLOURS[mode % len(MODE_COLOURS)]
        name = mode_names[mode] if 0 <= mode < len(mode_names) else str(mode)
        e = SceneEntity(timestamp=when, frame_id=FRAME_ID, id=f"drone/{did}")
        e.spheres.append(
            SpherePrimitive(pose=_pose(x, y, altitude_m), color=Color(r=r, g=g, b=b, a=a))
        )
        e.spheres[0].size.x = e.spheres[0].size.y = e.spheres[0].size.z = 3.0
        cyl = CylinderPrimitive(
            pose=_pose(x, y, 0.05),
            bottom_scale=1.0,
            top_scale=1.0,
            color=Color(r=r, g=g, b=b, a=0.25),
        )
        cyl.size.x, cyl.size.y, cyl.size.z = d, d, 0.1
        e.cylinders.append(cyl)
        e.texts.append(
            TextPrimitive(
                pose=_pose(x, y, altitude_m + 3.0),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=Color(r=1, g=1, b=1, a=1),
                text=f"{did} {name}",
            )
        )
        up.entities.append(e)
    for b, (bx, by) in enumerate(np.asarray(bases_xy_m, dtype=np.float64).reshape(-1, 2)):
        e = SceneEntity(timestamp=when, frame_id=FRAME_ID, id=f"base/{b}")
        cube = CubePrimitive(
            pose=_pose(float(bx), float(by), 0.5), color=Color(r=0.2, g=0.2, b=0.2, a=1.0)
        )
        cube.size.x, cube.size.y, cube.size.z = 4.0, 4.0, 1.0
        e.cubes.append(cube)
        up.entities.append(e)
    return up


class SceneBuilder:
    """Builds ``/swarm/scene`` updates fast: the SceneUpdate of the first state is kept and only
    its timestamps, positions, colours and labels are updated afterwards (same drones and bases).
    ``build(state)`` returns a message equal to ``scene_update(state, ...)``."""

    def __init__(
        self,
        bases_xy_m: Any,
        *,
        footprint_radius_m: float = 10.0,
        altitude_m: float = 20.0,
        mode_names: Sequence[str] = DEFAULT_MODE_NAMES,
    ) -> None:
        self._bases = bases_xy_m
        self._kw: dict[str, Any] = dict(
            footprint_radius_m=footprint_radius_m, altitude_m=altitude_m, mode_names=mode_names
        )
        self._mode_names = tuple(mode_names)
        self._ids: list[int] | None = None
        self._modes: list[int] = []
        self._up = SceneUpdate()
        self._stamps: list[Any] = []
        self._drones: list[tuple[Any, ...]] = []

    def build(self, state: SwarmState) -> SceneUpdate:
        """The SceneUpdate of ``state`` (the same object, updated in place, on each call)."""
        ids = np.asarray(state.drone_id).tolist()
        modes = np.asarray(state.mode).tolist()
        if ids != self._ids:
            self._up = scene_update(state, self._bases, **self._kw)
            self._ids, self._modes = ids, modes
            ents = self._up.entities
            # references to the sub-messages written on every call (valid while _up lives)
            self._stamps = [e.timestamp for e in ents]
            self._drones = [
                (
                    e.spheres[0],
                    e.cylinders[0],
                    e.texts[0],
                    e.spheres[0].pose.position,
                    e.cylinders[0].pose.position,
                    e.texts[0].pose.position,
                )
                for e in list(ents)[: len(ids)]
            ]
            return self._up
        ns = log_time_ns(state.t_s)
        sec, nanos = ns // 1_000_000_000, ns % 1_000_000_000
        for ts in self._stamps:
            ts.seconds, ts.nanos = sec, nanos
        xy = np.asarray(state.xy_m, dtype=np.float64).reshape(-1, 2).tolist()
        old_modes = self._modes
        for i, (sp, cy, tx, p1, p2, p3) in enumerate(self._drones):
            x, y = xy[i]
            p1.x = p2.x = p3.x = x
            p1.y = p2.y = p3.y = y
            mode = modes[i]
            if mode != old_modes[i]:
                r, g, b, a = MODE_COLOURS[mode % len(MODE_COLOURS)]
                sp.color.r, sp.color.g, sp.color.b, sp.color.a = r, g, b, a
                cy.color.r, cy.color.g, cy.color.b = r, g, b
                mn = self._mode_names
                tx.text = f"{ids[i]} {mn[mode] if 0 <= mode < len(mn) else mode}"
        self._modes = modes
        return self._up
