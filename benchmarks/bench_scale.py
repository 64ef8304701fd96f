"""Speed at scale: the cost of a simulated hour as the work grows (issue 6, part 4).

Configurations (each a separate ``swarmcity run`` process, traffic task, PM model, traffic
replayed from one recording per city so that only the swarm and the log are timed):

- 10, 30 and 100 drones over the 800 m SwarmCity, shared map;
- 10 and 30 drones with per-agent maps (``swarm.knowledge.map_mode=per_agent``);
- 10 drones over generated grid cities of 4x and 16x the area (netgenerate, 1600 m and 3200 m);
- the plain area (``--plain``, no SUMO; R_f 10 m, V_n 5 m/s, search cell 16 m, 5 bases):
  10 drones over 800 m and 3200 m, 100 drones over 3200 m, 30 drones over 800 m with the shared
  and with per-agent maps, and the ratios issue 15 sets targets for (3200 m / 800 m at 10
  drones <= 3; per drone-step, 100 drones over 3200 m / 10 over 800 m <= 0.6; per-agent /
  shared at 30 drones <= 2);
- the city scale (``--city-scale``): a real network (the DRT city of the wheel, 2.6 x 3.3 km, by
  default) with 1,500 cars, SUMO alone against 100 drones on the same live traffic (target <=
  1.5x).

Prints wall seconds per simulated hour and per drone-step (a drone-step = one drone, one control
tick), so that growth with the number of drones is visible, and each configuration's peak
resident memory (of the longer run's process). Usage:
``python benchmarks/bench_scale.py [--duration 600] [--skip-large] [--plain | --plain-only]
[--city-scale [--city-net NET] [--city-cars 1500] [--city-drones 100]] [--only KEY]
[--set KEY=VALUE] [--repeat N] [--json FILE]``. Start-up is timed separately (a short run of each
configuration) and removed; one untimed warm-up run fills the numba cache first.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "traffic.toml")
THIN_LOG = [
    "--set",
    "log.maps_period_s=600",
    "--set",
    "log.scene_period_s=5",
    "--set",
    "log.decisions=false",
]


PLAIN = [
    "scenarios/surveillance.toml",
    "--set",
    "swarm.motion.speed_m_s=5",
    "--set",
    "swarm.sensing.footprint_radius_m=10",
    "--set",
    "grid.search_cell_m=16",
    "--set",
    "swarm.behaviours.d_r_m=32",
    "--set",
    "swarm.behaviours.d_b_m=16",
    "--set",
    "swarm.behaviours.r_ff_m=128",
    "--set",
    "swarm.behaviours.r_dec_m=4.8",
    "--set",
    "area.n_bases=5",
]

#: Peak resident set of the last process :func:`swarmcity` ran, MiB.
LAST_PEAK_MIB = [0.0]


def swarmcity(*args: str) -> float:
    """Wall seconds of one ``swarmcity`` process (its peak RSS goes to ``LAST_PEAK_MIB``)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    err = proc.stderr.read() if proc.stderr else ""
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"failed: swarmcity {' '.join(args)}\n{err}")
    LAST_PEAK_MIB[0] = usage.ru_maxrss / 1024.0  # KiB on Linux
    return wall


def grid_net(path: Path, size_m: float) -> None:
    """A generated grid city of ``size_m`` square (120 m blocks, one lane each way)."""
    import sumo

    n = int(size_m // 120) + 1
    netgenerate = os.path.join(sumo.SUMO_HOME, "bin", "netgenerate")
    subprocess.run(
        [
            netgenerate,
            "--grid",
            "--grid.number",
            str(n),
            "--grid.length",
            "120",
            "--default.lanenumber",
            "1",
            "--sidewalks.guess",
            "--crossings.guess",
            "-o",
            str(path),
        ],
        check=True,
        capture_output=True,
    )


def timed_run(args: list[str], d_s: float, short_s: float) -> tuple[float, float]:
    """(wall s of a ``d_s`` run, wall s per simulated s net of start-up).

    The start-up (imports, city load, numba cache, log set-up) is removed by also timing a
    ``short_s`` run of the same configuration: per simulated s = (w(d_s) - w(short_s)) /
    (d_s - short_s).
    """
    long_args = [a.replace("{D}", str(d_s)) for a in args]
    short_args = [a.replace("{D}", str(short_s)) for a in args]
    w_short = swarmcity(*short_args)
    w_long = swarmcity(*long_args)
    return w_long, max(w_long - w_short, 0.0) / (d_s - short_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run")
    ap.add_argument("--skip-large", action="store_true", help="skip the 16x city")
    ap.add_argument("--plain", action="store_true", help="also the plain-area configurations")
    ap.add_argument(
        "--plain-only", action="store_true", help="only the plain-area configurations (no SUMO)"
    )
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument(
        "--city-scale",
        action="store_true",
        help="only the city-scale pair: a real network (--city-net) with --city-cars cars, SUMO"
        " alone against 100 drones on the same (live, same-seed) traffic",
    )
    ap.add_argument(
        "--city-net",
        type=Path,
        help="network of the city-scale pair (default: the DRT city of the eclipse-sumo wheel,"
        " tools/game/DRT/osm.net.xml, 2.6 x 3.3 km)",
    )
    ap.add_argument("--city-cars", type=int, default=1500, help="cars kept in the city-scale run")
    ap.add_argument("--city-drones", type=int, default=100, help="drones of the city-scale run")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        metavar="N",
        help="time the selected configurations N times, interleaved (a, b, a, b, ...), and report"
        " each one's median and every repeat's ratios: on a machine whose speed drifts, only"
        " paired repeats show whether a target is met",
    )
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="KEY",
        help="run only the plain configuration(s) with this key (plain800x10, plain3200x10,"
        " plain3200x100, plain800x30, plain800x30pa); repeatable",
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scenario override for every timed run, e.g. swarm.layers.max_step_epochs=1"
        " (to time the same code with a setting changed); repeatable",
    )
    a = ap.parse_args()
    if a.repeat < 1:
        raise SystemExit(f"--repeat: {a.repeat} is not a positive count of repeats")
    d_s = a.duration
    short_s = min(20.0, d_s / 10)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        common = ["--duration", "{D}", "--no-progress", *THIN_LOG]
        for kv in a.overrides:
            common += ["--set", kv]
        swarmcity("run", *PLAIN, "--duration", "20", "--no-progress", "--out", str(d / "w.mcap"))
        # a second warm-up over 3200 m: large maps use the threaded FTCS kernel (compiled then)
        big = ["--set", "area.width_m=3200", "--set", "area.height_m=3200", "--no-progress"]
        swarmcity("run", *PLAIN, *big, "--duration", "5", "--out", str(d / "b.mcap"))
        reps: list[list[dict[str, Any]]] = []
        for rep in range(a.repeat):
            if a.repeat > 1:
                print(f"repeat {rep + 1} of {a.repeat}", file=sys.stderr, flush=True)
            rows = []
            if a.city_scale:
                net = a.city_net or drt_net()
                rows += city_scale_rows(d, common, d_s, short_s, net, a.city_cars, a.city_drones)
            elif a.plain or a.plain_only:
                rows += plain_rows(d, common, d_s, short_s, a.only)
            if not (a.plain_only or a.city_scale):
                rows += city_rows(d, common, d_s, short_s, a.skip_large)
            reps.append(rows)
    report(reps, d_s, a.json)


def plain_rows(
    d: Path, common: list[str], d_s: float, short_s: float, only: list[str] | None = None
) -> list[dict[str, Any]]:
    """The plain-area configurations (no SUMO, no traffic); ``only``: keys to keep."""
    rows: list[dict[str, Any]] = []
    configs = [
        ("plain 800 m, 10 drones", "plain800x10", 800, 10, []),
        ("plain 3200 m, 10 drones", "plain3200x10", 3200, 10, []),
        ("plain 3200 m, 100 drones", "plain3200x100", 3200, 100, []),
        ("plain 800 m, 30 drones, shared map", "plain800x30", 800, 30, []),
        (
            "plain 800 m, 30 drones, per-agent maps",
            "plain800x30pa",
            800,
            30,
            ["--set", "swarm.knowledge.map_mode=per_agent"],
        ),
    ]
    unknown = set(only or ()) - {c[1] for c in configs}
    if unknown:
        raise SystemExit(f"--only: no plain configuration {sorted(unknown)}")
    for label, key, size, n, extra in configs:
        if only and key not in only:
            continue
        area = ["--set", f"area.width_m={size}", "--set", f"area.height_m={size}"]
        args = ["run", *PLAIN, "--out", str(d / "p.mcap"), "--drones", str(n), *common, *area]
        w, per_s = timed_run([*args, *extra], d_s, short_s)
        rows.append(row(label, key, n, w, per_s))
    return rows


def drt_net() -> Path:
    """The DRT city of the eclipse-sumo wheel (2.6 x 3.3 km, OSM-derived)."""
    import sumo

    return Path(sumo.__file__).resolve().parent / "tools" / "game" / "DRT" / "osm.net.xml"


def city_scale_rows(
    d: Path,
    common: list[str],
    d_s: float,
    short_s: float,
    net: Path,
    cars: int,
    drones: int,
) -> list[dict[str, Any]]:
    """SUMO alone (``--drones 0``) and ``drones`` drones on a real network with ``cars`` cars,
    both live SUMO with the same seed, so both runs simulate the same traffic."""
    if not net.is_file():
        raise SystemExit(f"--city-net: {net} is not a file (a SUMO .net.xml is expected)")
    rows: list[dict[str, Any]] = []
    city = ["--net", str(net), "--set", f"traffic.cars={cars}"]
    for n in (0, drones):
        label = f"{net.name}, {cars} cars, " + ("SUMO alone" if n == 0 else f"{n} drones")
        args = ["run", SCENARIO, *city, "--drones", str(n), "--out", str(d / "c.mcap"), *common]
        w, per_s = timed_run(args, d_s, short_s)
        rows.append(row(label, "cityscale0" if n == 0 else "cityscale", n, w, per_s))
    return rows


def row(label: str, key: str, n: int, wall_s: float, per_s: float) -> dict[str, Any]:
    print(
        f"  {label}: {wall_s:.1f} s, peak {LAST_PEAK_MIB[0]:.0f} MiB", file=sys.stderr, flush=True
    )
    return {
        "configuration": label,
        "key": key,
        "drones": n,
        "wall_s": wall_s,
        "per_sim_s": per_s,
        "peak_rss_mib": LAST_PEAK_MIB[0],
    }


def city_rows(
    d: Path, common: list[str], d_s: float, short_s: float, skip_large: bool
) -> list[dict[str, Any]]:
    """The city configurations (traffic recorded once per city, then replayed)."""
    rows: list[dict[str, Any]] = []
    rec = d / "rec.mcap"
    swarmcity(
        "run",
        SCENARIO,
        "--drones",
        "0",
        "--out",
        str(rec),
        *[x.replace("{D}", str(d_s)) for x in common],
    )
    replay = ["--set", "run.traffic_source=replay", "--set", f"run.replay_log={rec}"]
    configs: list[tuple[str, int, list[str]]] = []
    for n in (10, 30, 100):
        configs.append((f"800 m city, {n} drones, shared map", n, ["--drones", str(n)]))
    for n in (10, 30):
        configs.append(
            (
                f"800 m city, {n} drones, per-agent maps",
                n,
                ["--drones", str(n), "--set", "swarm.knowledge.map_mode=per_agent"],
            )
        )
    for label, n, extra in configs:
        out = str(d / "run.mcap")
        w, per_s = timed_run(
            ["run", SCENARIO, "--out", out, *common, *replay, *extra], d_s, short_s
        )
        rows.append(row(label, label, n, w, per_s))
    for factor, size in ((4, 1600.0), (16, 3200.0)):
        if factor == 16 and skip_large:
            continue
        net = d / f"grid{factor}.net.xml"
        grid_net(net, size)
        rec_g = d / f"rec{factor}.mcap"
        swarmcity(
            "run",
            SCENARIO,
            "--net",
            str(net),
            "--drones",
            "0",
            "--out",
            str(rec_g),
            *[x.replace("{D}", str(d_s)) for x in common],
        )
        label = f"{size:.0f} m grid city ({factor}x area), 10 drones"
        w, per_s = timed_run(
            [
                "run",
                SCENARIO,
                "--net",
                str(net),
                "--drones",
                "10",
                "--out",
                str(d / "g.mcap"),
                *common,
                "--set",
                "run.traffic_source=replay",
                "--set",
                f"run.replay_log={rec_g}",
            ],
            d_s,
            short_s,
        )
        rows.append(row(label, label, 10, w, per_s))
    return rows


#: Issue 15's targets: (label, numerator key, denominator key, per drone-step?, bound).
TARGETS = [
    ("3200 m / 800 m, 10 drones, per hour", "plain3200x10", "plain800x10", False, 3.0),
    (
        "100 drones 3200 m / 10 drones 800 m, per drone-step",
        "plain3200x100",
        "plain800x10",
        True,
        0.6,
    ),
    ("per-agent / shared maps, 30 drones, per hour", "plain800x30pa", "plain800x30", False, 2.0),
    ("city scale: drones and SUMO / SUMO alone, per hour", "cityscale", "cityscale0", False, 1.5),
]


def report(reps: list[list[dict[str, Any]]], d_s: float, json_path: Path | None) -> None:
    """Print the table (each configuration's median over the repeats, its largest peak RSS) and
    the issue-15 ratios where their rows exist (of the medians, and of each repeat); write the
    JSON (the medians, with every repeat's figure in ``per_sim_s_runs``)."""
    ticks_per_s = 1 / 0.1
    n_rep = len(reps)
    for rows in reps:
        for r in rows:
            r["s_per_sim_h"] = float(r["per_sim_s"]) * 3600.0
            r["us_per_drone_step"] = (
                float(r["per_sim_s"]) / (max(int(r["drones"]), 1) * ticks_per_s) * 1e6
            )
    merged: list[dict[str, Any]] = []
    for first in reps[0]:
        runs = [r for rows in reps for r in rows if r["key"] == first["key"]]
        m = dict(first)
        for col in ("wall_s", "per_sim_s", "s_per_sim_h", "us_per_drone_step"):
            m[col] = float(statistics.median(float(r[col]) for r in runs))
        m["peak_rss_mib"] = max(float(r["peak_rss_mib"]) for r in runs)
        m["per_sim_s_runs"] = [float(r["per_sim_s"]) for r in runs]
        merged.append(m)
    what = f"median of {n_rep} repeats, " if n_rep > 1 else ""
    print(f"cost of one simulated hour ({what}runs of {d_s:g} s net of start-up, thin log)")
    print(f"{'configuration':46s} {'s / sim h':>10s} {'µs / drone-step':>16s} {'peak MiB':>9s}")
    for r in merged:
        print(
            f"{r['configuration']:46s} {r['s_per_sim_h']:10.1f} {r['us_per_drone_step']:16.1f}"
            f" {r['peak_rss_mib']:9.0f}"
        )
    for label, num, den, per_step, bound in TARGETS:
        col = "us_per_drone_step" if per_step else "s_per_sim_h"
        ratios = []
        for rows in [merged, *reps]:
            by_key = {r["key"]: r for r in rows}
            if num in by_key and den in by_key:
                ratios.append(by_key[num][col] / max(by_key[den][col], 1e-12))
        if not ratios:
            continue
        verdict = "met" if ratios[0] <= bound else "NOT met"
        each = f"; each repeat: {', '.join(f'{x:.2f}' for x in ratios[1:])}" if n_rep > 1 else ""
        print(f"{label}: {ratios[0]:.2f} (target <= {bound:g}: {verdict}){each}")
    if json_path:
        import json

        tmp = json_path.with_name(json_path.name + ".partial")  # written beside, then renamed
        tmp.write_text(json.dumps({"duration_s": d_s, "repeats": n_rep, "rows": merged}, indent=1))
        os.replace(tmp, json_path)


if __name__ == "__main__":
    main()
