"""Geo-referenced logs: the net's own projection (pyproj), LocationFix and GeoJSON topics that
Foxglove's Map panel reads, checked on Braunschweig (bs.net.xml of the eclipse-sumo wheel)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from bridge.log import LogReader
from bridge.log import topics as T
from bridge.log.geo import (
    GeoFrame,
    GeoLogWriter,
    geo_frame_for,
    log_writer,
    net_geo_frame,
    net_location,
    street_codes,
    traffic_geojson,
)
from bridge.log.writer import LogWriter
from swarmcity.errors import SwarmCityError
from swarmcity.grid import GridGeometry

ROOT = Path(__file__).resolve().parents[2]


def _bs_net() -> Path:
    import sumo

    path = Path(sumo.__file__).parent / "tools" / "game" / "bs3d" / "bs.net.xml"
    if not path.exists():  # pragma: no cover - part of the eclipse-sumo wheel
        pytest.skip(f"{path} not in this eclipse-sumo wheel")
    return path


def _state(t_s: float, xy: Any) -> T.SwarmState:
    n = len(xy)
    return T.SwarmState(
        t_s, np.arange(n), np.asarray(xy, float), np.asarray(xy, float), np.zeros((n, 2)),
        np.zeros(n, dtype=np.int64), np.ones(n), np.zeros((n, 2), dtype=np.int64),
        ("traffic",) * n, np.ones(n, dtype=bool),
    )  # fmt: skip


def _geo_messages(path: Path) -> dict[str, list[tuple[str, Any]]]:
    """topic -> [(schema name, decoded message)] of every /geo topic, via Foxglove's schemas."""
    out: dict[str, list[tuple[str, Any]]] = {}
    with open(path, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = r.get_summary()
        assert summary is not None
        topics = [c.topic for c in summary.channels.values() if c.topic.startswith("/geo/")]
        if not topics:
            return out
        for schema, ch, _m, msg in r.iter_decoded_messages(topics=topics):
            out.setdefault(ch.topic, []).append((schema.name, msg))
    return out


def _coords(geojson: str) -> np.ndarray:
    """Every (lon, lat) of a GeoJSON FeatureCollection, (n, 2)."""
    pts: list[list[float]] = []

    def walk(c: Any) -> None:
        if isinstance(c[0], (int, float)):
            pts.append([float(c[0]), float(c[1])])
        else:
            for x in c:
                walk(x)

    for f in json.loads(geojson)["features"]:
        walk(f["geometry"]["coordinates"])
    return np.asarray(pts).reshape(-1, 2)


def test_projection_agrees_with_sumolib() -> None:
    import sumolib

    path = _bs_net()
    net = sumolib.net.readNet(str(path))
    xmin, ymin, _xmax, _ymax = net.getBoundary()
    frame = net_geo_frame(path, (xmin, ymin))
    assert frame is not None
    rng = np.random.default_rng(0)
    world = rng.random((20, 2)) * [1500.0, 2000.0]
    lon, lat = frame.lonlat(world)
    for (x, y), lo, la in zip(world, lon, lat, strict=True):
        ref_lon, ref_lat = net.convertXY2LonLat(x + xmin, y + ymin)
        assert lo == pytest.approx(ref_lon, abs=1e-9) and la == pytest.approx(ref_lat, abs=1e-9)
    # the net's convBoundary (UTM metres) spans its origBoundary (lon/lat, netconvert's own
    # numbers): the centres agree to 3e-4 degrees (~20 m); the UTM grid is slightly rotated
    # against the meridians, so the corners do not coincide exactly
    loc = net_location(path)
    cx0, cy0, cx1, cy1 = (float(v) for v in loc["convBoundary"].split(","))
    lo0, la0, lo1, la1 = (float(v) for v in loc["origBoundary"].split(","))
    lon, lat = frame.lonlat([[(cx0 + cx1) / 2 - xmin, (cy0 + cy1) / 2 - ymin]])
    assert lon[0] == pytest.approx((lo0 + lo1) / 2, abs=3e-4)
    assert lat[0] == pytest.approx((la0 + la1) / 2, abs=3e-4)


def test_anchor_places_the_origin_and_keeps_metres(tmp_path: Path) -> None:
    lat0, lon0 = 52.27, 10.53
    frame = GeoFrame.anchored(lat0, lon0)
    lon, lat = frame.lonlat([[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0]])
    assert (lon[0], lat[0]) == (pytest.approx(lon0, abs=1e-12), pytest.approx(lat0, abs=1e-12))
    # 1 km east / north, by the spherical approximation (R = 6371 km) to 0.5 %
    deg_per_km = 180.0 / (math.pi * 6371.0)
    assert lon[1] - lon0 == pytest.approx(deg_per_km / math.cos(math.radians(lat0)), rel=5e-3)
    assert lat[2] - lat0 == pytest.approx(deg_per_km, rel=5e-3)
    # a net without a projection has no frame; the anchor is used then
    plain = tmp_path / "plain.net.xml"
    plain.write_text('<net><location netOffset="0,0" projParameter="!"/></net>')
    city = SimpleNamespace(net_file=plain, offset_m=np.zeros(2))
    assert net_geo_frame(plain, (0, 0)) is None
    assert geo_frame_for(SimpleNamespace(city=SimpleNamespace(origin_lat_lon=())), city) is None
    got = geo_frame_for(SimpleNamespace(city=SimpleNamespace(origin_lat_lon=(lat0, lon0))), city)
    assert got is not None and got.proj == frame.proj


def test_traffic_cells_average_the_map() -> None:
    frame = GeoFrame.anchored(0.0, 0.0)
    geom = GridGeometry((0.0, 0.0), 2.0, (64, 32))  # 128 x 64 m: 2 x 1 cells of 64 m
    v = np.zeros((64, 32))
    v[:32, :] = 1.0  # first coarse cell: mean 1.0
    v[32:, :16] = 0.5  # second: half at 0.5 -> 0.25
    fc = json.loads(traffic_geojson(frame, v, geom).geojson)
    values = sorted(f["properties"]["value"] for f in fc["features"])
    assert values == [pytest.approx(0.25), pytest.approx(1.0)]
    assert json.loads(traffic_geojson(frame, np.zeros((64, 32)), geom).geojson)["features"] == []


def test_writer_writes_geo_topics_only_with_a_frame(tmp_path: Path) -> None:
    geom = GridGeometry((0.0, 0.0), 2.0, (40, 40))
    city = T.CityInfo(bases_m=((10.0, 10.0), (70.0, 10.0)))
    frame = GeoFrame.anchored(48.0, 11.0)
    paths = {}
    for name, f in (("geo", frame), ("plain", None)):
        log = log_writer(f, tmp_path / f"{name}.mcap", run=T.RunInfo(), city=city)
        assert isinstance(log, GeoLogWriter) == (f is not None) and isinstance(log, LogWriter)
        assert log.message_counts == {}
        with log:
            for k in range(4):
                log.write_state(_state(0.5 * k, [[5.0 + k, 5.0], [50.0, 60.0 - k]]))
            log.write_maps(0.0, {("traffic", "S2"): np.ones((40, 40))}, geom)
        paths[name] = log.path
    assert _geo_messages(paths["plain"]) == {}
    got = _geo_messages(paths["geo"])
    assert {s for m in got.values() for s, _ in m} == {"foxglove.LocationFix", "foxglove.GeoJSON"}
    fixes = [m for _, m in got[f"{T.GEO_DRONE_PREFIX}1"]]
    lon, lat = frame.lonlat([[50.0, 60.0 - k] for k in range(4)])
    assert [f.longitude for f in fixes] == pytest.approx(lon.tolist(), abs=1e-12)
    assert [f.latitude for f in fixes] == pytest.approx(lat.tolist(), abs=1e-12)
    bases = _coords(got[T.GEO_BASES][0][1].geojson)
    assert np.allclose(bases, np.column_stack(frame.lonlat([[10, 10], [70, 10]])), atol=1e-12)
    fp = json.loads(got[T.GEO_FOOTPRINTS][-1][1].geojson)["features"]
    assert [f["properties"]["drone"] for f in fp] == [0, 1]
    assert len(got[T.GEO_TRAFFIC]) == 1


def test_streets_grid_round_trips(tmp_path: Path) -> None:
    geom = GridGeometry((0.0, 0.0), 2.0, (6, 4))
    road = np.zeros((6, 4), bool)
    road[2, :] = True
    ped = np.zeros((6, 4), bool)
    ped[1, :] = ped[2, :] = True  # a road cell that is also walkable counts as road
    codes = street_codes(road, ped)
    assert codes[:, 0].tolist() == [0, 1, 2, 0, 0, 0]
    log = log_writer(None, tmp_path / "s.mcap", run=T.RunInfo(), streets=(codes, geom))
    with log:
        pass
    with LogReader(log.path) as r:
        (grid_msg,) = list(r.read(T.CITY_STREETS))  # raw bytes: not one of the decoded topics
        (scale,) = r.read(T.GRID_SCALE)
    g, arr, dtype = T.grid_from_message(Grid.FromString(grid_msg))
    assert dtype == "uint8" and g.shape == (6, 4)
    np.testing.assert_allclose(T.dequantise(arr, scale.scale, scale.offset, scale.nan_code), codes)


@pytest.mark.sumo
def test_braunschweig_run_writes_geo_topics_inside_the_city(tmp_path: Path) -> None:
    path = _bs_net()
    out = tmp_path / "bs.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", "--net", str(path), "--duration", "30",
         "--drones", "3", "--out", str(out), "--no-progress", "--set", "traffic.cars=60",
         "--set", "pedestrians.enabled=false"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    got = _geo_messages(out)
    drones = [t for t in got if t.startswith(T.GEO_DRONE_PREFIX)]
    assert sorted(drones) == [f"{T.GEO_DRONE_PREFIX}{i}" for i in range(3)]
    pts = [[m.longitude, m.latitude] for t in drones for s, m in got[t]]
    assert all(s == "foxglove.LocationFix" for t in drones for s, _ in got[t])
    for topic in (T.GEO_BASES, T.GEO_FOOTPRINTS, T.GEO_TRAFFIC):
        assert got[topic] and all(s == "foxglove.GeoJSON" for s, _ in got[topic])
        for _, m in got[topic]:
            pts.extend(_coords(m.geojson).tolist())
    xy = np.asarray(pts)
    # inside the network's own origBoundary (Braunschweig): 10.526-10.549 E, 52.270-52.289 N
    lo0, la0, lo1, la1 = (float(v) for v in net_location(path)["origBoundary"].split(","))
    assert (lo0, la0, lo1, la1) == pytest.approx((10.526, 52.270, 10.549, 52.289), abs=1e-3)
    assert xy[:, 0].min() >= lo0 and xy[:, 0].max() <= lo1
    assert xy[:, 1].min() >= la0 and xy[:, 1].max() <= la1
    # the log records the projection, and `swarmcity map --lonlat` draws degrees from it
    from analysis import maps, open_log

    data = open_log(out).data
    frame = maps.geo_frame(data)
    ref = net_geo_frame(path, data.city.offset_m)
    assert ref is not None
    corners = np.array([[0.0, 0.0], [500.0, 700.0], [1500.0, 2000.0]])
    np.testing.assert_allclose(np.array(frame.lonlat(corners)), np.array(ref.lonlat(corners)))
    png = tmp_path / "map.png"
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "map", str(out), "--out", str(png), "--lonlat"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert png.stat().st_size > 10_000


def test_lonlat_axes_give_the_degrees_of_the_projection() -> None:
    """Top/right ticks of a map over an anchored frame at 52 N 10 E: 1000 m east is
    0.014561 deg of longitude there (WGS84: pi a cos(phi) / (180 sqrt(1 - e^2 sin^2 phi)) =
    68,677 m per degree), 1000 m north 0.0089874 deg of latitude (111,267 m per degree)."""
    from analysis import plots

    frame = GeoFrame.anchored(52.0, 10.0)
    fig = plots.plot_map(np.ones((10, 10)), GridGeometry((0.0, 0.0), 100.0, (10, 10)))
    plots.add_geo_axes(fig, frame.lonlat)
    fig.canvas.draw()  # a secondary axis takes its limits from the parent's when drawn
    (ax,) = [a for a in fig.axes if a.child_axes]
    top, right = ax.child_axes
    x0, x1 = top.get_xlim()
    y0, y1 = right.get_ylim()
    assert x0 == pytest.approx(10.0, abs=1e-9)
    assert x1 - x0 == pytest.approx(1000.0 / 68_677.0, abs=1e-5)
    # latitude is read along x = 500 m, where the parallel through the origin curves 2e-7 deg
    # south of the grid line y = 0 (x^2 tan(phi) / (2 rho N))
    assert y0 == pytest.approx(52.0, abs=1e-6)
    assert y1 - y0 == pytest.approx(1000.0 / 111_267.0, abs=1e-6)
    assert top.get_xlabel().startswith("longitude") and right.get_ylabel().startswith("latitude")


def test_the_projection_rides_in_the_log_metadata() -> None:
    from analysis import maps

    frame = GeoFrame.anchored(52.0, 10.0)
    info = T.CityInfo.from_metadata(T.CityInfo(geo=frame.to_mapping()).to_metadata())
    back = GeoFrame.from_mapping(info.geo)
    assert back is not None and back.proj == frame.proj
    pts = np.array([[0.0, 0.0], [300.0, -200.0]])
    np.testing.assert_array_equal(np.array(back.lonlat(pts)), np.array(frame.lonlat(pts)))
    bare = T.CityInfo.from_metadata(T.CityInfo().to_metadata())
    with pytest.raises(SwarmCityError, match=r"no geographic projection.*drop --lonlat"):
        maps.geo_frame(SimpleNamespace(city=bare, path="plain.mcap"))  # type: ignore[arg-type]
