"""The city on the map: its streets, and geo-referenced topics for Foxglove's Map panel.

For a SUMO city, :class:`GeoLogWriter` writes ``/city/streets`` once at the start (a uint8
``foxglove.Grid`` on the fine grid: 0 open ground, 1 pedestrian way, 2 road; static, so that a 3D
panel, and a live viewer that connects late, shows the streets). When the city has a geographic
projection it also writes:

- ``/geo/drones/<id>``, ``foxglove.LocationFix``: each drone's true position (WGS84 lat/lon,
  altitude = flight altitude), at the ``/swarm/scene`` rate;
- ``/geo/bases``, ``foxglove.GeoJSON``: the charging bases (Points), once at the start;
- ``/geo/footprints``, ``foxglove.GeoJSON``: the drones' camera footprints (Polygons, 24-gons of
  radius R_f), with ``/swarm/scene``;
- ``/geo/maps/traffic``, ``foxglove.GeoJSON``: the traffic map (``traffic/S2`` if logged, else the
  first traffic layer) averaged over coarse cells of about :data:`TRAFFIC_CELL_M` (Polygons with
  their ``value``; cells below 1 % of the maximum are left out), with ``/maps``.

The projection (:class:`GeoFrame`) is the network's own ``<location netOffset=...
projParameter=...>`` (written by netconvert from OpenStreetMap), applied with pyproj exactly as
sumolib's ``net.convertXY2LonLat`` does: ``lon, lat = Proj(projParameter)(x_net - netOffset_x,
y_net - netOffset_y, inverse=True)``, with ``x_net = x_world + offset_m`` (the world frame of the
log is the net's frame shifted to the lower-left corner of its boundary). A synthetic city has no
projection; ``[city] origin_lat_lon = [lat, lon]`` anchors its world origin with a transverse
Mercator projection centred there. Without either, no geo topic is written.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from numpy.typing import NDArray

from bridge.log import topics as T
from bridge.log.writer import LogWriter
from swarmcity.errors import InputError
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]

#: Side of the coarse cells of ``/geo/maps/traffic``, metres (rounded to whole grid cells).
TRAFFIC_CELL_M = 64.0
#: Vertices of a footprint polygon.
CIRCLE_VERTICES = 24

_LOCATION = re.compile(r"<location\b[^>]*/?>", re.S)
_ATTR = re.compile(r'(\w+)="([^"]*)"')


@dataclass(frozen=True)
class GeoFrame:
    """World metres -> WGS84 longitude/latitude.

    Attributes:
        proj: PROJ string of the projected frame (``projParameter`` of the net).
        net_offset_m: SUMO ``netOffset`` (net = projected + netOffset), metres.
        world_offset_m: the log's world offset (world = net - offset), metres.
        source: where the projection came from (net file or ``city.origin_lat_lon``).
    """

    proj: str
    net_offset_m: tuple[float, float] = (0.0, 0.0)
    world_offset_m: tuple[float, float] = (0.0, 0.0)
    source: str = ""

    def __post_init__(self) -> None:
        import pyproj

        try:
            object.__setattr__(self, "_proj", pyproj.Proj(self.proj))
        except pyproj.exceptions.CRSError as exc:
            raise InputError(
                f"{self.source or 'projection'}: cannot use projection {self.proj!r}: {exc}"
            ) from None

    def lonlat(self, xy_world_m: Any) -> tuple[FloatArray, FloatArray]:
        """(lon, lat) in degrees, each (n,), of world points (n, 2) in metres."""
        xy = np.asarray(xy_world_m, dtype=np.float64).reshape(-1, 2)
        x = xy[:, 0] + (self.world_offset_m[0] - self.net_offset_m[0])
        y = xy[:, 1] + (self.world_offset_m[1] - self.net_offset_m[1])
        lon, lat = self._proj(x, y, inverse=True)  # type: ignore[attr-defined]
        return np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)

    def to_mapping(self) -> dict[str, Any]:
        """The frame as the log's ``city`` metadata records it (:attr:`CityInfo.geo`)."""
        return {
            "proj": self.proj,
            "net_offset_m": list(self.net_offset_m),
            "world_offset_m": list(self.world_offset_m),
            "source": self.source,
        }

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> GeoFrame | None:
        """Inverse of :meth:`to_mapping`; None for {} (a log of a city with no projection)."""
        if not m.get("proj"):
            return None
        nx, ny = m.get("net_offset_m", (0.0, 0.0))
        wx, wy = m.get("world_offset_m", (0.0, 0.0))
        return cls(
            str(m["proj"]), (float(nx), float(ny)), (float(wx), float(wy)), m.get("source", "")
        )

    @classmethod
    def anchored(cls, lat_deg: float, lon_deg: float) -> GeoFrame:
        """A local transverse Mercator frame whose origin (0, 0) is at ``(lat_deg, lon_deg)``."""
        proj = (
            f"+proj=tmerc +lat_0={lat_deg!r} +lon_0={lon_deg!r} +k=1 +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )
        return cls(proj, source="city.origin_lat_lon")


def net_location(net_file: str | Path) -> dict[str, str]:
    """The attributes of the ``<location>`` element of a SUMO network ({} if none)."""
    with open(net_file, encoding="utf-8", errors="replace") as fh:
        head = fh.read(1 << 16)
    m = _LOCATION.search(head)
    return dict(_ATTR.findall(m.group(0))) if m else {}


def net_geo_frame(net_file: str | Path, world_offset_m: Any) -> GeoFrame | None:
    """The projection of a network (None if it has none: ``projParameter="!"`` or absent)."""
    loc = net_location(net_file)
    proj = loc.get("projParameter", "!").strip()
    if not proj or proj == "!":
        return None
    try:
        ox, oy = (float(v) for v in loc.get("netOffset", "0,0").split(","))
    except ValueError:
        raise InputError(
            f"{net_file}: <location netOffset=...> should be 'x,y', got {loc.get('netOffset')!r}"
        ) from None
    wx, wy = (float(v) for v in np.asarray(world_offset_m, dtype=np.float64).reshape(2))
    return GeoFrame(proj, (ox, oy), (wx, wy), source=str(net_file))


def geo_frame_for(scenario: Any, city: Any | None) -> GeoFrame | None:
    """The run's projection: the net's own, else ``[city] origin_lat_lon``, else None."""
    if city is not None:
        frame = net_geo_frame(city.net_file, city.offset_m)
        if frame is not None:
            return frame
    anchor = tuple(getattr(scenario.city, "origin_lat_lon", ()) or ())
    if len(anchor) == 2:
        return GeoFrame.anchored(float(anchor[0]), float(anchor[1]))
    return None


# --- messages ---------------------------------------------------------------------------------


def location_fixes(
    frame: GeoFrame, t_s: float, drone_ids: Any, xy_m: Any, altitude_m: float
) -> list[tuple[str, LocationFix]]:
    """(topic, LocationFix) of each drone at ``t_s``."""
    lon, lat = frame.lonlat(xy_m)
    out = []
    stamp = T.stamp(t_s)
    for did, lo, la in zip(np.asarray(drone_ids).tolist(), lon.tolist(), lat.tolist(), strict=True):
        fix = LocationFix(
            frame_id=f"drone/{did}", latitude=la, longitude=lo, altitude=float(altitude_m)
        )
        fix.timestamp.CopyFrom(stamp)
        fix.position_covariance_type = LocationFix.PositionCovarianceType.UNKNOWN
        out.append((f"{T.GEO_DRONE_PREFIX}{did}", fix))
    return out


def _geojson(features: list[dict[str, Any]]) -> GeoJSON:
    collection = {"type": "FeatureCollection", "features": features}
    return GeoJSON(geojson=orjson.dumps(collection).decode())


def _ring(lon: FloatArray, lat: FloatArray) -> list[list[float]]:
    pts = np.column_stack([lon, lat]).tolist()
    return [*pts, pts[0]]


def bases_geojson(frame: GeoFrame, bases_m: Any) -> GeoJSON:
    """The bases as GeoJSON Points."""
    lon, lat = frame.lonlat(bases_m)
    feats = [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [lo, la]},
            "properties": {"name": f"base {b}", "style": {"color": "#333333"}},
        }
        for b, (lo, la) in enumerate(zip(lon.tolist(), lat.tolist(), strict=True))
    ]
    return _geojson(feats)


def footprints_geojson(
    frame: GeoFrame, drone_ids: Any, xy_m: Any, radius_m: float, labels: list[str]
) -> GeoJSON:
    """Each drone's footprint as a GeoJSON Polygon (``CIRCLE_VERTICES``-gon of ``radius_m``)."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    a = np.linspace(0.0, 2.0 * math.pi, CIRCLE_VERTICES, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)]) * radius_m  # (V, 2)
    pts = (xy[:, None, :] + ring[None, :, :]).reshape(-1, 2)
    lon, lat = frame.lonlat(pts)
    lon, lat = lon.reshape(len(xy), -1), lat.reshape(len(xy), -1)
    feats = [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [_ring(lon[i], lat[i])]},
            "properties": {"name": labels[i], "drone": int(did)},
        }
        for i, did in enumerate(np.asarray(drone_ids).tolist())
    ]
    return _geojson(feats)


def traffic_geojson(
    frame: GeoFrame, values: Any, geometry: GridGeometry, cell_m: float = TRAFFIC_CELL_M
) -> GeoJSON:
    """A (nx, ny) map on ``geometry`` averaged over coarse cells of ~``cell_m`` as Polygons
    with a ``value`` property and a colour from white (0) to red (the maximum)."""
    k = max(1, round(cell_m / geometry.cell_m))
    v = T.coarsen(np.asarray(values, dtype=np.float64), k)
    side = geometry.cell_m * k
    finite = np.isfinite(v)
    vmax = float(v[finite].max()) if finite.any() else 0.0
    feats: list[dict[str, Any]] = []
    if vmax > 0:
        ii, jj = np.nonzero(finite & (v > 0.01 * vmax))
        x0 = geometry.origin_m[0] + ii * side
        y0 = geometry.origin_m[1] + jj * side
        corners = np.stack(
            [
                np.column_stack([x0, y0]),
                np.column_stack([x0 + side, y0]),
                np.column_stack([x0 + side, y0 + side]),
                np.column_stack([x0, y0 + side]),
            ],
            axis=1,
        ).reshape(-1, 2)
        lon, lat = frame.lonlat(corners)
        lon, lat = lon.reshape(-1, 4), lat.reshape(-1, 4)
        for n, (i, j) in enumerate(zip(ii.tolist(), jj.tolist(), strict=True)):
            val = float(v[i, j])
            level = round(255 * (1.0 - val / vmax))
            colour = f"#ff{level:02x}{level:02x}"
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [_ring(lon[n], lat[n])]},
                    "properties": {
                        "name": f"{val:.3g}",
                        "value": val,
                        "style": {"color": colour, "fillColor": colour, "fillOpacity": 0.5},
                    },
                }
            )
    return _geojson(feats)


def traffic_layer(layers: dict[tuple[str, str], Any]) -> Any | None:
    """The traffic map to draw: ``traffic/S2`` if present, else the first traffic layer."""
    if ("traffic", "S2") in layers:
        return layers[("traffic", "S2")]
    for (task, _layer), values in layers.items():
        if task == "traffic":
            return values
    return None


# --- writer -----------------------------------------------------------------------------------


def street_codes(road: Any, ped: Any) -> NDArray[np.uint8]:
    """(nx, ny) codes of ``/city/streets``: 0 = open ground, 1 = pedestrian way, 2 = road."""
    road_b = np.asarray(road, dtype=bool)
    return np.where(road_b, 2, np.where(np.asarray(ped, dtype=bool), 1, 0)).astype(np.uint8)


class GeoLogWriter(LogWriter):
    """A :class:`LogWriter` that also writes the city's streets and, with a projection, the geo
    topics (module docstring).

    Args:
        geo: the run's projection, or None (no geo topics).
        streets: ((nx, ny) :func:`street_codes`, their grid geometry), written once at t = 0 on
            ``/city/streets`` (a uint8 ``foxglove.Grid``, scale in ``/maps/meta``), or None.
        Other arguments: :class:`LogWriter`.
    """

    def __init__(
        self,
        *args: Any,
        geo: GeoFrame | None,
        streets: tuple[Any, GridGeometry] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.geo = geo
        self._streets = streets

    def open(self) -> None:
        super().open()
        if self._streets is not None:
            codes, geometry = self._streets
            self._write_grid(T.CITY_STREETS, 0.0, codes, geometry, "uint8", 1)
        if self.geo is not None and len(self.city.bases_m):
            self._write_proto(T.GEO_BASES, 0.0, bases_geojson(self.geo, self.city.bases_m))

    def write_state(self, state: T.SwarmState, *, force: bool = False) -> bool:
        if self.geo is None:
            return super().write_state(state, force=force)
        scene_due = force or self.due("scene", state.t_s)
        wrote = super().write_state(state, force=force)
        if scene_due and len(np.asarray(state.drone_id)):
            self._write_geo_state(state)
        return wrote

    def _write_geo_state(self, state: T.SwarmState) -> None:
        assert self.geo is not None
        t_s = state.t_s
        for topic, fix in location_fixes(
            self.geo, t_s, state.drone_id, state.xy_m, self._altitude_m
        ):
            self._write_proto(topic, t_s, fix)
        names = self.run.mode_names
        labels = [
            f"drone {d} {names[m] if 0 <= m < len(names) else m}"
            for d, m in zip(
                np.asarray(state.drone_id).tolist(), np.asarray(state.mode).tolist(), strict=True
            )
        ]
        gj = footprints_geojson(
            self.geo, state.drone_id, state.xy_m, self._footprint_radius_m, labels
        )
        self._write_proto(T.GEO_FOOTPRINTS, t_s, gj)

    def write_maps(
        self,
        t_s: float,
        layers: Any,
        geometry: GridGeometry,
        *,
        force: bool = False,
    ) -> bool:
        wrote = super().write_maps(t_s, layers, geometry, force=force)
        if wrote and self.geo is not None:
            values = traffic_layer(dict(layers))
            if values is not None:
                self._write_proto(T.GEO_TRAFFIC, t_s, traffic_geojson(self.geo, values, geometry))
        return wrote


def log_writer(
    geo: GeoFrame | None,
    *args: Any,
    streets: tuple[Any, GridGeometry] | None = None,
    **kwargs: Any,
) -> LogWriter:
    """A :class:`GeoLogWriter` when there are streets or a projection, else a plain
    :class:`LogWriter`."""
    if geo is None and streets is None:
        return LogWriter(*args, **kwargs)
    return GeoLogWriter(*args, geo=geo, streets=streets, **kwargs)
