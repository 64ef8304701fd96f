"""Sub-commands of the ``city`` package: ``swarmcity city build``, ``show`` and ``import``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from city.config import CitySettings, load_city_settings
from swarmcity.config import read_toml
from swarmcity.errors import InputError

CITY_HELP = """\
The city: build the SUMO network (netconvert, cached by input hash in $SWARMCITY_CACHE or
~/.cache/swarmcity), rasterise it on the 2 m grid, place the charging bases and describe the
demand. Without a scenario file the built-in 800 m SwarmCity layout is used.
"""

BUILD_HELP = """\
Build (or fetch from the cache) the city of a scenario and print a summary. Use --net (and
optionally --routes) to bring your own SUMO network instead of the built-in layout.
"""

SHOW_HELP = """\
Draw a map of the city (districts, roads, sidewalks, bases, scale bar) to a PNG and print a
summary (road length and area, junctions, traffic lights, lanes).
"""


def _settings(args: argparse.Namespace) -> CitySettings:
    data: dict[str, Any] = {}
    source = "defaults"
    if args.scenario:
        data = read_toml(Path(args.scenario))
        source = str(args.scenario)
    city = dict(data.get("city", {}))
    if args.net:
        city["net"] = str(args.net)
    if args.routes:
        if not (args.net or city.get("net")):
            raise InputError("--routes needs --net (a route file belongs to your own network)")
        city["routes"] = str(args.routes)
    if args.cache:
        city["cache_dir"] = str(args.cache)
    data = {**data, "city": city}
    return load_city_settings(data, source=source)


def summary_lines(city: Any) -> list[str]:
    """Human-readable summary of a built :class:`city.model.City`."""
    s = city.stats
    w, h = city.bbox_m
    ox, oy = city.offset_m
    built = "cached" if city.build.cached else f"netconvert {city.build.seconds:.2f} s"
    if city.settings.city.net:
        built = f"your network, cached as {city.build.digest}"
    lines = [
        f"network      {city.net_file}",
        f"box          {w:.0f} m x {h:.0f} m, world offset ({ox:.2f}, {oy:.2f}) m",
        f"build        {built}",
        f"roads        {s['road_edge_length_m'] / 1000:.2f} km of car edges, "
        f"{s['car_lane_length_m'] / 1000:.2f} km of car lanes ({s['car_lanes']:.0f} lanes)",
        f"road area    {s['road_area_m2'] / 1e4:.2f} ha = {100 * s['road_share']:.1f} % of area "
        f"(+ sidewalks etc. {100 * s['street_share']:.1f} %)",
        f"junctions    {s['junctions']:.0f}, traffic lights {s['traffic_lights']:.0f}",
        f"districts    {', '.join(city.rasters.district_names[1:])}",
        f"bases        {len(city.bases_m)}: "
        + ", ".join(f"({x:.0f}, {y:.0f})" for x, y in city.bases_m),
        f"demand       {city.settings.traffic.cars} cars over {len(city.demand.car_edges)} edges,"
        f" walkers now {city.demand.pedestrian_target(0.0)}",
    ]
    return lines


def _cmd_build(args: argparse.Namespace) -> int:
    from city.model import load_city

    city = load_city(_settings(args), force_build=args.rebuild)
    print("\n".join(summary_lines(city)))
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from city.model import load_city
    from city.plot import plot_city

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out {out}: the city map is a PNG; give a file name ending in .png")
    if out.is_dir():
        raise InputError(f"--out {out}: is a directory; give a .png file name")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create its directory ({exc.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise InputError(f"--out {out}: its directory is not writable")
    city = load_city(_settings(args))
    plot_city(city, out)
    print("\n".join(summary_lines(city)))
    print(f"map          {out}")
    return 0


IMPORT_HELP = """\
Bring your own city from OpenStreetMap in one command: netconvert the OSM file (sidewalks,
crossings and traffic lights guessed, ramps, isolated pieces removed, geometry and the UTM
projection kept, so logs of the city carry geo topics for Foxglove's Map panel), place the bases
on reachable open ground, write DIR/city.net.xml and a scenario DIR/scenario.toml for that city,
and print the city summary. DIR must be new or empty.
"""


def _cmd_import(args: argparse.Namespace) -> int:
    from city.osm_import import demand_for, import_osm

    r = import_osm(args.osm, args.out)
    lines = summary_lines(r.city)
    lines[0] = f"network      {r.net_file}"
    lines[2] = f"build        netconvert {r.netconvert_s:.2f} s"
    cars, walkers = demand_for(r.city)
    lines[-1] = (
        f"demand       {cars} cars over {len(r.city.demand.car_edges)} edges, "
        f"{walkers} walkers at the daily peak (scenario)"
    )
    print("\n".join(lines))
    print(f"scenario     {r.scenario_file}")
    print(f"next:        swarmcity run {r.scenario_file}")
    print(f"             swarmcity run --net {r.net_file} --duration 600")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario", nargs="?", default=None, metavar="SCENARIO.toml",
        help="scenario file; its [city], [traffic], [pedestrians], [environment] are used",
    )  # fmt: skip
    p.add_argument("--net", help="your own SUMO .net.xml (overrides [city] net)")
    p.add_argument("--routes", help="route/trip file of your net; weights where cars go")
    p.add_argument(
        "--cache", help="cache directory (default $SWARMCITY_CACHE or ~/.cache/swarmcity)"
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this package's sub-commands to the ``swarmcity`` parser."""
    fmt = argparse.RawDescriptionHelpFormatter
    city = sub.add_parser("city", help="build and inspect the city", description=CITY_HELP,
                          formatter_class=fmt)  # fmt: skip
    csub = city.add_subparsers(dest="city_command", metavar="ACTION")
    city.set_defaults(func=lambda a: (city.print_help(), 2)[1])
    b = csub.add_parser("build", help="build the network and print a summary",
                        description=BUILD_HELP, formatter_class=fmt)  # fmt: skip
    _common(b)
    b.add_argument("--rebuild", action="store_true", help="ignore the cache and run netconvert")
    b.set_defaults(func=_cmd_build)
    s = csub.add_parser("show", help="draw the city map to a PNG", description=SHOW_HELP,
                        formatter_class=fmt)  # fmt: skip
    _common(s)
    s.add_argument("--out", default="city.png", help="output PNG (directories are created)")
    s.set_defaults(func=_cmd_show)
    i = csub.add_parser("import", help="build a city from an OpenStreetMap file",
                        description=IMPORT_HELP, formatter_class=fmt,
                        epilog="example:\n  swarmcity city import map.osm --out mycity\n"
                        "  swarmcity run mycity/scenario.toml --live")  # fmt: skip
    i.add_argument("osm", metavar="FILE.osm[.gz]", help="OpenStreetMap XML (e.g. an export)")
    i.add_argument("--out", required=True, metavar="DIR", help="new or empty directory")
    i.set_defaults(func=_cmd_import)
