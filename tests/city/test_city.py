"""The city product without SUMO stepping: layout, build cache, rasters, bases, environment."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from city.build import build_layout_net, sumo_binary
from city.config import load_city_settings
from city.layout import swarmcity_layout
from city.model import City, load_city
from swarmcity.errors import ConfigError, InputError


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def city(cache: Path) -> City:
    return load_city(load_city_settings({"city": {"cache_dir": str(cache)}}))


def test_build_is_cached_and_deterministic(cache: Path) -> None:
    a = build_layout_net(swarmcity_layout(), cache)
    b = build_layout_net(swarmcity_layout(), cache)
    assert b.cached and a.digest == b.digest
    fresh = build_layout_net(swarmcity_layout(), cache / "other", force=True)
    assert fresh.digest == a.digest

    def body(p: Path) -> str:
        text = p.read_text()
        return text[text.index("<net ") :]

    assert body(fresh.net_file) == body(a.net_file)


def test_frame_and_rasters(city: City) -> None:
    assert city.bbox_m == (800.0, 800.0)
    assert city.geometry.shape == (400, 400)
    for r in (city.rasters.road, city.rasters.ped, city.rasters.district, city.rasters.area):
        assert r.data.shape == (400, 400) and r.geometry == city.geometry
    assert 0.15 <= city.stats["road_share"] <= 0.30
    assert 0.20 <= city.stats["street_share"] <= 0.35
    assert city.stats["traffic_lights"] >= 4


def test_districts_and_facilities_where_the_layout_says(city: City) -> None:
    r = city.rasters
    geom = city.geometry
    for name, poly in {**city.districts}.items():
        c = poly.mean(axis=0)
        i, j = geom.index_of(c)
        assert r.district_names[r.district.data[i, j]] == name
    for building, district in [
        ("station_hall", "station"),
        ("airport_terminal", "airport"),
        ("stadium_stands", "stadium"),
    ]:
        c = city.buildings[building].mean(axis=0)
        i, j = geom.index_of(c)
        assert r.district_names[r.district.data[i, j]] == district
    # no car road through the park (interior 20 m from its border), but footpaths inside
    park = r.district.data == r.code_of("park")
    xs, ys = geom.centres()
    inner = (
        park & (xs[:, None] > 320) & (xs[:, None] < 480) & (ys[None, :] > 520) & (ys[None, :] < 765)
    )
    assert not (r.road.data & inner).any()
    assert (r.ped.data & inner).sum() > 100


def test_bases_on_open_reachable_ground(city: City) -> None:
    assert city.bases_m.shape == (5, 2)
    geom = city.geometry
    idx = geom.index_of(city.bases_m)
    streets = city.rasters.road.data | city.rasters.ped.data
    xs, ys = geom.centres()
    for (i, j), b in zip(idx, city.bases_m, strict=True):
        assert city.rasters.area.data[i, j] and not streets[i, j]
        d = np.hypot(xs[:, None] - b[0], ys[None, :] - b[1])
        assert d[city.rasters.ped.data].min() <= city.settings.city.base_reach_m
        assert d[streets].min() >= city.settings.city.base_clearance_m - 1.5
    # nominal spec bases kept where already open
    assert np.allclose(city.bases_m[0], (200, 200))


def test_environment_orderings(city: City) -> None:
    env = city.environment
    noon = 4 * 3600.0  # start 08:00 -> 12:00
    park, centre = city.districts["park"].mean(axis=0), city.districts["centre"].mean(axis=0)
    ind, res = (
        city.districts["industrial"].mean(axis=0),
        city.districts["residential_south"].mean(axis=0),
    )
    pts = np.array([park, centre, ind, res])
    t = env.temperature(pts[:, 0], pts[:, 1], noon)
    assert t[0] < t[1] - 1.0
    h = env.humidity(pts[:, 0], pts[:, 1], noon)
    assert h[0] > h[1]
    p = env.pollution(pts[:, 0], pts[:, 1], noon)
    assert p[2] > p[3] + 10
    assert env.grid("temperature", noon).shape == (400, 400)
    for got, want in zip(env.sample(pts[:, 0], pts[:, 1], noon), (t, h, p), strict=True):
        np.testing.assert_array_equal(got, want)
    # afternoon warmer than night
    assert (
        env.temperature(centre[:1], centre[1:], 7 * 3600)[0]
        > env.temperature(centre[:1], centre[1:], 20 * 3600)[0]
    )
    # cars' NOx raises the field locally and decays
    before = env.pollution(np.array([400.0]), np.array([300.0]), noon)[0]
    env.add_emissions(np.array([[400.0, 300.0]] * 20), np.full(20, 5.0), 1.0)
    # the smoothed car field is refreshed at most every car_refresh_s of simulated time
    later = noon + env.config.car_refresh_s
    after = env.pollution(np.array([400.0]), np.array([300.0]), later)[0]
    assert after > before
    env.add_emissions(np.zeros((0, 2)), np.zeros(0), 3600.0)
    latest = later + env.config.car_refresh_s
    assert env.pollution(np.array([400.0]), np.array([300.0]), latest)[0] < after


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"pedestrians\.date"):
        load_city_settings({"pedestrians": {"date": "15/05/2024"}}, "s.toml")
    with pytest.raises(ConfigError, match=r"traffic\.cars"):
        load_city_settings({"traffic": {"cars": -1}}, "s.toml")
    with pytest.raises(ConfigError, match=r"stadium_event\.end_s"):
        load_city_settings({"traffic": {"stadium_event": {"begin_s": 10, "end_s": 5}}})
    assert load_city_settings({"swarm": {"x": 1}}).traffic.cars == 150


def test_pedestrian_counts_differ_by_day_and_time(city: City) -> None:
    import datetime as dt
    from dataclasses import replace

    from city.demand import Clock

    wk = replace(city.demand, clock=Clock(dt.datetime(2024, 5, 15, 8, 30)))
    we = replace(city.demand, clock=Clock(dt.datetime(2024, 5, 18, 15, 0)))
    assert we.pedestrian_target(0) > 1.25 * wk.pedestrian_target(0) > 0
    names = city.rasters.district_names
    pw, pe = wk.pedestrian_destination_weights(0), we.pedestrian_destination_weights(0)
    park = wk.ped_edge_district == names.index("park")
    work = np.isin(
        wk.ped_edge_district, [names.index(n) for n in ("centre", "station", "industrial")]
    )
    assert pe[park].sum() > pw[park].sum() and pw[work].sum() > pe[work].sum()


def make_netgenerate_net(path: Path) -> Path:
    """A 5 x 5 grid network (150 m blocks) with sidewalks, made with netgenerate."""
    cmd = [sumo_binary("netgenerate"), "--grid", "--grid.number", "5", "--grid.length", "150",
           "--default.lanenumber", "1", "--sidewalks.guess", "true", "--crossings.guess", "true",
           "--offset.x", "1000", "--offset.y", "500", "--no-turnarounds", "true",
           "--output-file", str(path)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    return path


def test_bring_your_own_city(tmp_path: Path) -> None:
    net = make_netgenerate_net(tmp_path / "grid.net.xml")
    routes = tmp_path / "trips.xml"
    routes.write_text('<routes><trip id="a" depart="0" from="A0A1" to="B1B2"/></routes>\n')
    c = load_city(load_city_settings({"city": {"net": str(net), "routes": str(routes),
                                               "cache_dir": str(tmp_path / "c")}}))  # fmt: skip
    assert abs(c.bbox_m[0] - 600) < 20 and abs(c.bbox_m[1] - 600) < 20
    assert c.rasters.road.data.mean() > 0.05 and c.rasters.ped.data.any()
    assert c.bases_m.shape == (5, 2)
    idx = c.geometry.index_of(c.bases_m)
    assert not (c.rasters.road.data | c.rasters.ped.data)[idx[:, 0], idx[:, 1]].any()
    assert c.demand.car_edge_weight.max() == 2.0
    # bases the user places must be on the map: inside the area around the network's streets
    x0, _, y0, _ = c.geometry.extent_m
    far = (x0 - 500.0, y0 + 100.0)

    def own(bases: list[list[float]]) -> City:
        cfg = {"net": str(net), "cache_dir": str(tmp_path / "c"), "bases": bases}
        return load_city(load_city_settings({"city": cfg}))

    with pytest.raises(InputError, match=r"city\.bases\[1\] = \(100, -400\) m is outside") as e:
        own([list(c.bases_m[0]), [100.0, -400.0]])
    assert str(net) in str(e.value)
    with pytest.raises(InputError, match=r"city\.bases\[0\]"):
        own([list(far)])
    kept = own([list(c.bases_m[2])])
    assert np.allclose(kept.bases_m, c.bases_m[2:3])
    # a route file none of whose trips ends on a car edge (the DRT game's buses name only
    # stops) would change nothing: a clear error naming the file
    stops = tmp_path / "stops.rou.xml"
    stops.write_text('<routes><trip id="b" depart="0"><stop busStop="s1" duration="9"/></trip>'
                     "</routes>\n")  # fmt: skip
    with pytest.raises(InputError, match=r"city\.routes: no trip, flow or route of .*stops") as e:
        load_city(load_city_settings({"city": {"net": str(net), "routes": str(stops),
                                               "cache_dir": str(tmp_path / "c")}}))  # fmt: skip
    assert "1 found" in str(e.value)


def test_box_blur_by_hand() -> None:
    """Box passes with zero padding, renormalised by the blurred ones-mask, worked by hand.

    3 x 3 impulse, r = 1, one pass: the 3 x 3 box sum is 1 everywhere; the in-bounds counts are
    4 (corners), 6 (edges), 9 (centre). 1 x 5 impulse at 0, r = 1, two passes: sums [1, 1, 0,
    0, 0] then [2, 2, 1, 0, 0]; ones-mask [2, 3, 3, 3, 2] then [5, 8, 9, 8, 5].
    """
    from city.environment import box_blur

    imp = np.zeros((3, 3))
    imp[1, 1] = 1.0
    want = np.array([[1 / 4, 1 / 6, 1 / 4], [1 / 6, 1 / 9, 1 / 6], [1 / 4, 1 / 6, 1 / 4]])
    np.testing.assert_allclose(box_blur(imp, 1, passes=1), want, rtol=1e-12)
    row = np.zeros((1, 5))
    row[0, 0] = 1.0
    want_row = np.array([[2 / 5, 2 / 8, 1 / 9, 0.0, 0.0]])
    np.testing.assert_allclose(box_blur(row, 1, passes=2), want_row, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(box_blur(row.T, 1, passes=2), want_row.T, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(box_blur(imp, 0), imp)  # r = 0 is the identity


@pytest.mark.parametrize(("shape", "r"), [((100, 100), 2), ((37, 61), 3), ((64, 40), 6)])
def test_box_blur_keeps_flat_fields_and_mass_centre(shape: tuple[int, int], r: int) -> None:
    """A flat field stays flat (renormalised edges); a mirrored field blurs mirrored."""
    from city.environment import box_blur

    flat = np.full(shape, 3.5)
    np.testing.assert_allclose(box_blur(flat, r), flat, rtol=1e-12)
    rng = np.random.default_rng(r)
    a = rng.random(shape) * (rng.random(shape) < 0.3) * 10 ** rng.uniform(-5, 5)
    got, mirrored = box_blur(a[::-1, ::-1], r), box_blur(a, r)[::-1, ::-1]
    np.testing.assert_allclose(got, mirrored, rtol=1e-9, atol=1e-12 * a.max())
