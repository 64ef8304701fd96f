"""Bring your own city from OpenStreetMap: ``swarmcity city import FILE.osm[.gz] --out DIR``.

Steps (:func:`import_osm`):

1. **Check** the file before anything is written: it must be an OSM XML file (``<osm ...>``) and
   hold at least one way whose ``highway`` type becomes a road for passenger cars under the type
   map used (SUMO's ``osmNetconvert.typ.xml`` + :data:`TYPE_OVERLAY`); otherwise
   :class:`~swarmcity.errors.InputError` (exit 2) names the file and what was expected.
2. **netconvert** with :data:`NETCONVERT_OPTIONS`: sidewalks and crossings guessed (walking areas
   built), traffic lights guessed from the OSM signals and joined, ramps guessed, junction
   clusters and roundabouts joined, isolated pieces removed (only the largest connected
   component is kept), every shape point of the OSM ways kept, and the UTM projection stored in
   the net's ``<location projParameter=...>`` (so logs of the city carry geo topics).
3. **The city** is built from that net the way ``swarmcity run --net`` builds any user net
   (:func:`city.model.load_city`): rasters, bases moved to reachable open ground
   (:mod:`city.bases`), demand on its car edges.
4. **A scenario** ``DIR/scenario.toml`` for that city (the net, the bases as placed, cars and
   walkers scaled to its road length) and the city summary are written; ``DIR`` is built beside
   its final place and renamed when complete, and an existing ``DIR`` with files is never
   touched.
"""

from __future__ import annotations

import gzip
import os
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from city.build import sumo_binary
from swarmcity.errors import CityBuildError, InputError

#: Overrides of SUMO's OSM type map: race tracks and service roads (parking aisles, yards,
#: driveways) carry cars in this tool. Later type files override earlier ones in netconvert.
TYPE_OVERLAY = """\
<types>
    <type id="highway.raceway" numLanes="2" speed="27.78" priority="15" oneway="false"
          allow="passenger private taxi bus coach delivery truck emergency motorcycle"/>
    <type id="highway.service" numLanes="1" speed="5.56" priority="1" oneway="false"
          allow="passenger private taxi delivery emergency motorcycle pedestrian bicycle"/>
</types>
"""

NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--proj.utm", "true",               # store the UTM projection in <location>
    "--sidewalks.guess", "true",        # sidewalks on urban roads
    "--crossings.guess", "true",        # pedestrian crossings at junctions
    "--walkingareas", "true",
    "--tls.guess-signals", "true",      # traffic lights from OSM highway=traffic_signals
    "--tls.guess", "true",              # ... and at big junctions
    "--tls.discard-simple", "true",
    "--tls.join", "true",
    "--tls.default-type", "static",
    "--ramps.guess", "true",            # motorway on/off ramps
    "--junctions.join", "true",         # OSM junction clusters -> one junction
    "--roundabouts.guess", "true",
    "--remove-edges.isolated", "true",  # remove isolated pieces ...
    "--keep-edges.components", "1",     # ... keep the largest connected component
    "--geometry.remove", "false",       # keep every shape point of the OSM ways
    "--output.street-names", "true",
    "--seed", "0",
    "--no-warnings", "true",
)  # fmt: skip

#: Cars per km of car lanes, walkers per km of car road in the written scenario: the densities
#: of the built-in SwarmCity (150 cars on 26.6 km of car lanes, 300 walkers on 21.8 km of roads).
CARS_PER_LANE_KM = 5.6
WALKERS_PER_ROAD_KM = 14.0


@dataclass(frozen=True)
class ImportResult:
    """What ``swarmcity city import`` made."""

    directory: Path
    net_file: Path
    scenario_file: Path
    city: Any
    netconvert_s: float


def _open(path: Path) -> IO[bytes]:
    if path.suffix == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def _type_map() -> dict[str, bool]:
    """highway value -> whether netconvert makes a road for passenger cars of it."""
    import sumo

    base = Path(sumo.SUMO_HOME) / "data" / "typemap" / "osmNetconvert.typ.xml"
    out: dict[str, bool] = {}
    for root in (ET.parse(base).getroot(), ET.fromstring(TYPE_OVERLAY)):
        for t in root.iter("type"):
            tid = t.get("id", "")
            if not tid.startswith("highway."):
                continue
            allow, disallow = t.get("allow"), t.get("disallow", "")
            if t.get("discard") == "true":
                cars = False
            elif allow is not None:
                cars = "passenger" in allow.split()
            else:
                cars = "passenger" not in disallow.split()
            out[tid.split(".", 1)[1]] = cars
    return out


def check_osm(path: Path) -> int:
    """Number of ways that become car roads; raises :class:`InputError` if the file is not OSM
    XML or has none."""
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected an OpenStreetMap .osm or .osm.gz)")
    drivable = _type_map()
    n_ways = n_car = 0
    try:
        with _open(path) as fh:
            it = ET.iterparse(fh, events=("start", "end"))
            _ev, root = next(it)
            if root.tag != "osm":
                raise InputError(
                    f"{path}: not an OpenStreetMap file (root element <{root.tag}>, expected <osm>)"
                )
            for ev, el in it:
                if ev != "end" or el.tag != "way":
                    continue
                n_ways += 1
                for tag in el.iter("tag"):
                    if tag.get("k") == "highway" and drivable.get(tag.get("v", ""), False):
                        n_car += 1
                        break
                el.clear()
    except (ET.ParseError, OSError, EOFError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not an OpenStreetMap XML file ({exc})") from None
    if n_car == 0:
        raise InputError(
            f"{path}: no drivable road ({n_ways} ways, none with a highway=* type that carries "
            "cars, e.g. residential, primary, service); nothing to simulate"
        )
    return n_car


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(
            f"--out {out}: exists and is not an empty directory; choose a new one "
            "(an import never writes over your files)"
        )


def run_netconvert(osm: Path, directory: Path) -> tuple[Path, float]:
    """netconvert ``osm`` into ``directory/city.net.xml``; returns (net, seconds)."""
    typ = directory / "overlay.typ.xml"
    typ.write_text(TYPE_OVERLAY)
    import sumo

    base = Path(sumo.SUMO_HOME) / "data" / "typemap" / "osmNetconvert.typ.xml"
    net = directory / "city.net.xml"
    cmd = [
        sumo_binary("netconvert"),
        "--osm-files", str(osm.resolve()),
        "--type-files", f"{base},{typ}",
        "--output-file", str(net),
        *NETCONVERT_OPTIONS,
    ]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0 or not net.exists():
        msg = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise CityBuildError(
            f"netconvert failed on {osm} (exit {proc.returncode}): " + " | ".join(msg)
        )
    return net, seconds


def demand_for(city: Any) -> tuple[int, int]:
    """(cars, peak walkers) of the written scenario, scaled to the city's roads (>= 10 each)."""
    s = city.stats
    cars = max(10, round(CARS_PER_LANE_KM * s["car_lane_length_m"] / 1000.0))
    walkers = max(10, round(WALKERS_PER_ROAD_KM * s["road_edge_length_m"] / 1000.0))
    return cars, walkers


def scenario_text(net: Path, city: Any, out_log: Path) -> str:
    """A scenario TOML for the imported city (absolute paths)."""
    s = city.stats
    cars, walkers = demand_for(city)
    bases = ", ".join(f"[{x:.1f}, {y:.1f}]" for x, y in city.bases_m)
    w, h = city.bbox_m
    return f"""\
# Scenario of a city imported from OpenStreetMap by `swarmcity city import`.
# Box {w:.0f} m x {h:.0f} m, {s["road_edge_length_m"] / 1000:.2f} km of car roads.
# Run:  swarmcity run {out_log.parent / "scenario.toml"}

[run]
task = "traffic"
out = "{out_log}"

[city]
net = "{net}"
bases = [{bases}]   # placed on reachable open ground at import

[traffic]
cars = {cars}   # {CARS_PER_LANE_KM:g} per km of car lanes

[pedestrians]
count = {walkers}   # {WALKERS_PER_ROAD_KM:g} per km of car roads, at the daily peak
"""


def import_osm(osm_file: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> ImportResult:
    """Import an OSM file as a city in ``out_dir`` (see the module docstring)."""
    from city.config import load_city_settings
    from city.model import load_city

    osm = Path(osm_file).expanduser()
    out = Path(out_dir).expanduser().resolve()
    _check_out(out)
    check_osm(osm)
    for what, path in (("the OSM file", osm.resolve()), ("--out", out)):
        if "," in str(path):
            raise InputError(
                f"{what} {path}: netconvert splits its file lists at commas, so the path must "
                "not contain ','; rename it or choose another directory"
            )
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        tmp_net, seconds = run_netconvert(osm, tmp)
        settings = load_city_settings(
            {"city": {"net": str(tmp_net), "cache_dir": str(tmp / "cache")}}, source=str(osm)
        )
        try:
            city = load_city(settings)
        except CityBuildError as exc:
            raise InputError(f"{osm}: {exc} after netconvert; nothing to simulate") from None
        net = out / "city.net.xml"
        scenario = out / "scenario.toml"
        (tmp / "scenario.toml").write_text(scenario_text(net, city, out / "run.mcap"))
        shutil.rmtree(tmp / "cache", ignore_errors=True)
        (tmp / "overlay.typ.xml").unlink()
        _check_out(out)
        if out.exists():
            out.rmdir()  # empty (checked)
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ImportResult(out, net, scenario, city, seconds)
