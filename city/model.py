"""The built city: network, demand, frame, rasters, bases, districts, environment.

Entry point: :func:`load_city` (settings -> :class:`City`). The same pipeline serves the
built-in layout and a user's own network (``[city] net = "..."``, optional ``routes``).

World frame = SUMO network coordinates minus ``offset_m``; for the built-in layout the net is
built without normalisation, so the offset is (0, 0) and the box is ``size_m`` square; for a
user net the offset is the lower-left corner of its ``convBoundary``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from city import assembled
from city.bases import open_ground, place_bases, road_medoids
from city.build import BuildResult, build_layout_net, import_net
from city.config import CitySettings
from city.demand import Clock, DemandModel, parse_route_file, route_file_weights, write_vtypes
from city.environment import Environment
from city.layout import Layout, rect, spec_bases, swarmcity_layout
from city.rasters import CityRasters, Raster, burn_polygon, net_lane_shapes, rasterise_city
from swarmcity.errors import CityBuildError, InputError
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class City:
    """A built city (contracts.md "City product").

    Attributes:
        net_file: the SUMO network.
        vtypes_file: additional file with the vehicle and walker types.
        routes_file: the user's route file, if any (used to weight the demand).
        offset_m: (2,) net coordinates of the world origin: world = net - offset.
        bbox_m: (width, height) of the world box, metres.
        rasters: road / ped / district / area masks on the fine grid.
        bases_m: (B, 2) charging bases, world metres.
        districts: name -> (K, 2) polygon, world metres.
        buildings: name -> (K, 2) polygon (facilities' large buildings).
        demand: per-edge demand and the scenario clock.
        environment: temperature, humidity and NOx fields.
        settings: the settings it was built from.
        build: how the network was built (cache, seconds).
    """

    net_file: Path
    vtypes_file: Path
    routes_file: Path | None
    offset_m: FloatArray
    bbox_m: tuple[float, float]
    rasters: CityRasters
    bases_m: FloatArray
    districts: dict[str, FloatArray]
    buildings: dict[str, FloatArray]
    demand: DemandModel
    environment: Environment
    settings: CitySettings
    build: BuildResult
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def geometry(self) -> GridGeometry:
        return self.rasters.geometry

    def to_world(self, xy_net_m: FloatArray) -> FloatArray:
        """Net coordinates (..., 2) -> world frame (..., 2), metres."""
        return np.asarray(xy_net_m, dtype=np.float64) - self.offset_m

    def to_net(self, xy_world_m: FloatArray) -> FloatArray:
        """World frame (..., 2) -> net coordinates (..., 2), metres."""
        return np.asarray(xy_world_m, dtype=np.float64) + self.offset_m


def read_net(path: Path) -> Any:
    """Read a network with sumolib (internal lanes, crossings and walking areas included)."""
    import sumolib

    try:
        return sumolib.net.readNet(str(path), withInternal=True, withPedestrianConnections=True)
    except Exception as exc:  # sumolib raises plain exceptions on bad XML
        raise InputError(f"cannot read SUMO network {path}: {exc}") from None


def _edge_tables(
    net: Any, offset: FloatArray, codes: NDArray[np.int16], geom: GridGeometry
) -> dict[str, Any]:
    car, car_xy, ped, ped_xy = [], [], [], []
    for e in net.getEdges(withInternal=False):
        if e.getFunction() != "":
            continue
        lanes = e.getLanes()
        shape = np.asarray(lanes[0].getShape(), dtype=np.float64)[:, :2] - offset
        mid = shape[len(shape) // 2] if len(shape) > 2 else shape.mean(axis=0)
        if any(ln.allows("passenger") for ln in lanes) and e.getLength() >= 15.0:
            car.append(e.getID())
            car_xy.append(mid)
        if any(ln.allows("pedestrian") for ln in lanes) and e.getLength() >= 5.0:
            ped.append(e.getID())
            ped_xy.append(mid)
    if not car:
        raise CityBuildError("the network has no edge of >= 15 m that allows passenger cars")

    def district_of(xy: list[FloatArray]) -> NDArray[np.int64]:
        arr = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        idx = np.clip(geom.index_of(arr), 0, np.asarray(geom.shape) - 1)
        return codes[idx[:, 0], idx[:, 1]].astype(np.int64)

    return {
        "car": tuple(car), "car_xy": np.asarray(car_xy), "car_d": district_of(car_xy),
        "ped": tuple(ped), "ped_xy": np.asarray(ped_xy).reshape(-1, 2),
        "ped_d": district_of(ped_xy),
    }  # fmt: skip


def _closure(
    net: Any, settings: CitySettings, offset: FloatArray, centre_xy: FloatArray
) -> tuple[str, tuple[str, ...]]:
    cfg = settings.traffic.closure
    if not cfg.enabled:
        return "", ()
    if cfg.edge:
        if not net.hasEdge(cfg.edge):
            raise InputError(f"traffic.closure.edge: edge {cfg.edge!r} is not in the network")
        edge = net.getEdge(cfg.edge)
    else:
        best, best_d = None, np.inf
        for e in net.getEdges(withInternal=False):
            car_lanes = [ln for ln in e.getLanes() if ln.allows("passenger")]
            if len(car_lanes) < 2:
                continue
            sh = np.asarray(e.getShape(), dtype=np.float64)[:, :2] - offset
            d = float(np.min(np.sum((sh - centre_xy) ** 2, axis=1)))
            if d < best_d:
                best, best_d = e, d
        if best is None:
            raise InputError("traffic.closure: no multi-lane edge found; name one in 'edge'")
        edge = best
    lanes = [ln for ln in edge.getLanes() if ln.allows("passenger")]
    if cfg.lane == -1:
        return edge.getID(), tuple(ln.getID() for ln in lanes)
    if cfg.lane >= len(lanes):
        raise InputError(
            f"traffic.closure.lane: edge {edge.getID()} has {len(lanes)} car lanes, got {cfg.lane}"
        )
    return edge.getID(), (lanes[cfg.lane].getID(),)


def load_city(settings: CitySettings, force_build: bool = False) -> City:
    """Build (or fetch from the cache) and assemble the city described by ``settings``.

    The network is built once per content (:mod:`city.build`), and the assembled city is kept
    beside it (:mod:`city.assembled`): a second load with the same network, route file,
    settings and code reads it back, bit for bit. ``force_build`` rebuilds both.
    """
    cc = settings.city
    t0 = time.perf_counter()
    layout: Layout | None = None
    if cc.net:
        build = import_net(cc.net, cc.cache_dir)
    else:
        layout = swarmcity_layout(cc.size_m)
        build = build_layout_net(layout, cc.cache_dir, force=force_build)
    kept = assembled.kept_path(build, settings)
    if kept is not None and not force_build:
        city = assembled.recall(kept)
        if isinstance(city, City):
            vtypes = write_vtypes(build.directory / "vtypes.add.xml")
            stats = {**city.stats, "load_s": time.perf_counter() - t0}
            return dataclasses.replace(city, vtypes_file=vtypes, build=build, stats=stats)
    city = _assemble(settings, build, layout, t0)
    if kept is not None:
        assembled.keep(kept, city)
    return city


def _assemble(settings: CitySettings, build: BuildResult, layout: Layout | None, t0: float) -> City:
    """The city of ``settings`` on the built network ``build`` (:func:`load_city`'s work)."""
    cc = settings.city
    net = read_net(build.net_file)
    if layout is not None:
        offset = np.zeros(2)
        bbox = (layout.size_m, layout.size_m)
    else:
        xmin, ymin, xmax, ymax = net.getBoundary()
        offset = np.array([xmin, ymin], dtype=np.float64)
        bbox = (float(xmax - xmin), float(ymax - ymin))
    if bbox[0] <= 0 or bbox[1] <= 0:
        raise InputError(f"city.net: network {build.net_file} has an empty boundary {bbox}")
    dl = cc.cell_m
    geom = GridGeometry((0.0, 0.0), dl, (int(np.ceil(bbox[0] / dl)), int(np.ceil(bbox[1] / dl))))

    lanes = net_lane_shapes(net, tuple(offset))
    junctions = []
    for node in net.getNodes():
        if any(ln.allows("passenger") for e in node.getIncoming() for ln in e.getLanes()):
            shp = node.getShape()
            if shp and len(shp) >= 3:
                junctions.append(np.asarray(shp, dtype=np.float64)[:, :2] - offset)
    if layout is not None:
        districts = dict(layout.districts)
        buildings = dict(layout.buildings)
        plazas = list(layout.plazas.values())
        area = None
    else:
        districts = {"city": rect(0.0, 0.0, bbox[0], bbox[1])}
        buildings, plazas, area = {}, [], None
    rasters = rasterise_city(geom, lanes, junctions, list(districts.items()), plazas, area)
    if layout is None:
        streets = rasters.road.data | rasters.ped.data
        dist_m = ndimage.distance_transform_edt(~streets) * dl
        rasters = CityRasters(
            rasters.road, rasters.ped, rasters.district,
            Raster(dist_m <= cc.area_margin_m, geom), rasters.district_names,
        )  # fmt: skip

    blocked = np.zeros(geom.shape, dtype=bool)
    for poly in buildings.values():
        burn_polygon(blocked, geom, poly)
    ok = open_ground(
        rasters.road.data, rasters.ped.data, rasters.area.data, blocked, dl,
        cc.base_clearance_m, cc.base_reach_m,
    )  # fmt: skip
    if cc.bases:
        nominal = np.asarray(cc.bases, dtype=np.float64)
    elif layout is not None and cc.n_bases == 5:
        nominal = layout.default_bases
    elif layout is not None:
        nominal = spec_bases(bbox[0], bbox[1], cc.n_bases)
    else:  # a user's network: spread the bases over its roads
        nominal = road_medoids(rasters.road.data, geom, cc.n_bases)
    if cc.bases:
        check_given_bases(nominal, rasters.area.data, geom, src=cc.net)
    bases = place_bases(nominal, ok, geom, keep_given=bool(cc.bases))

    names = rasters.district_names
    tables = _edge_tables(net, offset, rasters.district.data, geom)
    if layout is not None:
        dw = settings.traffic.district_weights.as_dict()
        district_weight = np.array([0.0] + [dw.get(n, 1.0) for n in names[1:]])
    else:
        district_weight = np.ones(len(names))
    routes = Path(cc.routes).expanduser() if cc.routes else None
    edge_w = (
        route_file_weights(routes, tables["car"])
        if routes is not None
        else np.ones(len(tables["car"]))
    )
    if routes is not None:
        check_route_edges(routes, net, src=cc.net)
    clock = Clock(settings.pedestrians.start)
    centre_xy = districts["centre"].mean(axis=0) if "centre" in districts else np.array(bbox) / 2.0
    closure_edge, closure_lanes = _closure(net, settings, offset, centre_xy)
    demand = DemandModel(
        district_names=names,
        car_edges=tables["car"], car_edge_xy_m=tables["car_xy"], car_edge_district=tables["car_d"],
        car_edge_weight=edge_w,
        ped_edges=tables["ped"], ped_edge_xy_m=tables["ped_xy"], ped_edge_district=tables["ped_d"],
        district_weight=district_weight,
        traffic=settings.traffic, pedestrians=settings.pedestrians, clock=clock,
        closure_edge=closure_edge, closure_lanes=closure_lanes,
    )  # fmt: skip
    codes = rasters.district.data

    def frac(name: str) -> FloatArray:
        return (
            (codes == names.index(name)).astype(np.float64)
            if name in names
            else np.zeros(geom.shape)
        )

    environment = Environment(
        geometry=geom, centre=frac("centre"), industrial=frac("industrial"), park=frac("park"),
        road=rasters.road.data.astype(np.float64), config=settings.environment, clock=clock,
    )  # fmt: skip
    vtypes = write_vtypes(build.directory / "vtypes.add.xml")
    stats = network_stats(net, rasters)
    stats["load_s"] = time.perf_counter() - t0
    return City(
        net_file=build.net_file, vtypes_file=vtypes, routes_file=routes, offset_m=offset,
        bbox_m=bbox, rasters=rasters, bases_m=bases, districts=districts, buildings=buildings,
        demand=demand, environment=environment, settings=settings, build=build, stats=stats,
    )  # fmt: skip


#: Attributes of route-file elements that hold edge ids (one, or a space-separated list).
_EDGE_ATTRS = ("from", "to", "via", "edges")


def route_edges(path: Path) -> set[str]:
    """Every edge id a SUMO route/trip file names (trips, flows, routes, person stages)."""
    root = parse_route_file(path)
    edges: set[str] = set()
    for el in root.iter():
        for attr in _EDGE_ATTRS:
            value = el.get(attr)
            if value:
                edges.update(value.split())
    return edges


def check_given_bases(bases_m: NDArray[np.float64], area: NDArray[np.bool_], geom: GridGeometry,
                      src: str = "") -> None:  # fmt: skip
    """Refuse bases the user placed (``city.bases``, world metres (B, 2)) that are outside the
    monitored area (``area``, (nx, ny) cells of ``geom``): the drones would start off the map.

    Raises:
        InputError: naming ``city.bases[i]``, the position and the area's extent.
    """
    x0, x1, y0, y1 = geom.extent_m
    for i, p in enumerate(np.asarray(bases_m, dtype=np.float64).reshape(-1, 2)):
        idx = geom.index_of(p)
        if not (geom.contains_index(idx) and area[idx[0], idx[1]]):
            raise InputError(
                f"city.bases[{i}] = ({p[0]:g}, {p[1]:g}) m is outside the monitored area of "
                f"{src or 'the SwarmCity layout'} (x {x0:.0f}..{x1:.0f} m, y {y0:.0f}..{y1:.0f} "
                "m; on a network of your own, cells within city.area_margin_m of its streets); "
                "give bases on the map"
            )


def check_route_edges(path: Path, net: Any, src: str = "") -> None:
    """Refuse a route file written for another network: every edge it names must be in ``net``.

    Raises:
        InputError: naming the file, how many edges are missing and a few of them.
    """
    names = route_edges(path)
    missing = sorted(e for e in names if not net.hasEdge(e))
    if missing:
        few = ", ".join(repr(e) for e in missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise InputError(
            f"city.routes: {len(missing)} of the {len(names)} edges named in {path} are not in "
            f"the network {src or 'city.net'} ({few}); was it written for another network?"
        )


def network_stats(net: Any, rasters: CityRasters) -> dict[str, float]:
    """Summary figures: car-road length (m, edges), car-lane length (m), junctions, traffic
    lights, car lanes, road and pedestrian share of the area (fractions)."""
    road_len = lane_len = 0.0
    n_lanes = 0
    for e in net.getEdges(withInternal=False):
        if e.getFunction() != "":
            continue
        car = [ln for ln in e.getLanes() if ln.allows("passenger")]
        if car:
            road_len += e.getLength()
            lane_len += sum(ln.getLength() for ln in car)
            n_lanes += len(car)
    area = rasters.area.data
    cell_area = rasters.geometry.cell_m**2
    return {
        "road_edge_length_m": road_len,
        "car_lane_length_m": lane_len,
        "car_lanes": float(n_lanes),
        "junctions": float(sum(1 for n in net.getNodes() if n.getType() != "dead_end")),
        "traffic_lights": float(len(net.getTrafficLights())),
        "road_area_m2": float((rasters.road.data & area).sum() * cell_area),
        "road_share": float((rasters.road.data & area).sum() / max(area.sum(), 1)),
        "ped_share": float((rasters.ped.data & area).sum() / max(area.sum(), 1)),
        "street_share": float(
            ((rasters.road.data | rasters.ped.data) & area).sum() / max(area.sum(), 1)
        ),
    }
