"""``swarmcity city import``: OpenStreetMap -> netconvert -> a city and a scenario that fly.

Real netconvert on the OSM file of the eclipse-sumo wheel (the Spreewaldring) and on a few
streets written by hand (tests/data/few_streets.osm); the flight is a real ``swarmcity run``.
"""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from bridge.cli import main
from bridge.log import topics as T
from bridge.log.geo import net_geo_frame, net_location
from city.bases import open_ground
from city.osm_import import check_osm, import_osm

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
FEW = DATA / "few_streets.osm"


def _spreewaldring() -> Path:
    import sumo

    path = Path(sumo.__file__).parent / "tools" / "game" / "racing" / "spreewaldring.osm"
    if not path.exists():  # pragma: no cover - part of the eclipse-sumo wheel
        pytest.skip(f"{path} not in this eclipse-sumo wheel")
    return path


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("osm")
    return {
        "few": import_osm(FEW, d / "few"),
        "spree": import_osm(_spreewaldring(), d / "spree"),
    }


def test_not_osm_or_no_road_is_exit_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    not_osm = tmp_path / "notes.osm"
    not_osm.write_text("these are my notes, not a map\n")
    svg = tmp_path / "drawing.osm"
    svg.write_text('<?xml version="1.0"?><svg xmlns="http://www.w3.org/2000/svg"></svg>')
    cases = [
        (not_osm, "not an OpenStreetMap XML file"),
        (svg, "not an OpenStreetMap file (root element <{http://www.w3.org/2000/svg}svg>"),
        (DATA / "footpaths_only.osm", "no drivable road (2 ways"),
        (tmp_path / "missing.osm", "file not found"),
    ]
    for path, expected in cases:
        out = tmp_path / f"out-{path.stem}"
        rc = main(["city", "import", str(path), "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2, err
        assert str(path) in err and expected in err and "Traceback" not in err
        assert not out.exists()


def test_existing_output_is_never_touched(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["city", "import", str(FEW), "--out", str(out)]) == 2
    assert "exists and is not an empty directory" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "keep me"


def test_a_comma_in_a_path_is_exit_2_before_netconvert(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """netconvert splits its file lists at commas: the import says so and writes nothing."""
    out = tmp_path / "bs,drt"
    assert main(["city", "import", str(FEW), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "must not contain ','" in err and str(out) in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    odd = tmp_path / "a,b"
    odd.mkdir()
    osm = odd / "few.osm"
    osm.write_bytes(FEW.read_bytes())
    assert main(["city", "import", str(osm), "--out", str(tmp_path / "ok")]) == 2
    assert "the OSM file" in capsys.readouterr().err and not (tmp_path / "ok").exists()


def test_drivable_ways_follow_the_type_map(tmp_path: Path) -> None:
    # few_streets: 1 primary + 2 + 4 residential carry cars, the footway does not
    assert check_osm(FEW) == 7
    gz = tmp_path / "few_streets.osm.gz"
    gz.write_bytes(gzip.compress(FEW.read_bytes()))
    assert check_osm(gz) == 7  # .osm.gz is read as well


def test_few_streets_city(imported: dict[str, object]) -> None:
    r = imported["few"]
    city = r.city  # type: ignore[attr-defined]
    assert r.net_file.exists() and r.scenario_file.exists()  # type: ignore[attr-defined]
    assert not list(r.directory.glob("*.tmp*"))  # type: ignore[attr-defined]
    # the projection is kept: the net's centre lies inside the OSM file's <bounds>
    frame = net_geo_frame(r.net_file, city.offset_m)  # type: ignore[attr-defined]
    assert frame is not None and "+proj=utm" in frame.proj
    lon, lat = frame.lonlat([[city.bbox_m[0] / 2, city.bbox_m[1] / 2]])
    assert 11.5748 < lon[0] < 11.5800 and 48.1368 < lat[0] < 48.13936
    # a 3 x 4 grid of ~120 m blocks: 3 x ~360 m + 4 x ~240 m of two-way streets
    s = city.stats
    assert 0.8 * 2 * (3 * 360 + 4 * 240) < s["road_edge_length_m"] < 1.2 * 2 * (3 * 360 + 4 * 240)
    assert s["traffic_lights"] >= 1  # the signal of Hauptstraße
    assert s["street_share"] > s["road_share"]  # sidewalks were guessed
    net_text = r.net_file.read_text()  # type: ignore[attr-defined]
    assert 'function="crossing"' in net_text and 'function="walkingarea"' in net_text
    # bases on reachable open ground of the default settings
    cc = city.settings.city
    rs = city.rasters
    ok = open_ground(
        rs.road.data, rs.ped.data, rs.area.data, np.zeros(rs.road.data.shape, bool),
        cc.cell_m, cc.base_clearance_m, cc.base_reach_m,
    )  # fmt: skip
    idx = city.geometry.index_of(city.bases_m)
    assert ok[idx[:, 0], idx[:, 1]].all()
    # the scenario names the net, pins the bases and scales the demand
    sc = tomllib.loads(r.scenario_file.read_text())  # type: ignore[attr-defined]
    assert sc["city"]["net"] == str(r.net_file)  # type: ignore[attr-defined]
    assert np.allclose(sc["city"]["bases"], city.bases_m, atol=0.06)
    assert sc["traffic"]["cars"] >= 10


def test_spreewaldring_city(imported: dict[str, object]) -> None:
    r = imported["spree"]
    city = r.city  # type: ignore[attr-defined]
    loc = net_location(r.net_file)  # type: ignore[attr-defined]
    assert "+proj=utm" in loc["projParameter"]
    # the race track became car roads (the overlay type map), a few km of them
    assert city.stats["road_edge_length_m"] > 2000
    assert len(city.demand.car_edges) >= 10
    assert len(city.bases_m) == city.settings.city.n_bases


@pytest.mark.sumo
def test_imported_scenario_flies(imported: dict[str, object], tmp_path: Path) -> None:
    """The written scenario runs as it is (a short flight here; the 10-minute flights of both
    imports are in the report of issue 14)."""
    r = imported["few"]
    out = tmp_path / "few.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", str(r.scenario_file), "--duration", "60",  # type: ignore[attr-defined]
         "--drones", "3", "--out", str(out), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for c in reader.get_summary().channels.values()}  # type: ignore[union-attr]
        end = [json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=[T.RUN_END])]
    assert end[-1]["status"] == "completed" and end[-1]["t_s"] == pytest.approx(60.0, abs=0.6)
    assert T.GEO_BASES in topics and f"{T.GEO_DRONE_PREFIX}0" in topics  # the city is on the map
