"""The default swarm on real networks: does it spread out, find the traffic, keep apart?

Flies the default swarm (10 drones, BB-SvA, traffic task, seed 1) for one hour on the networks
shipped with the eclipse-sumo wheel, each with and without its own route file where it has one:

- ``bs``: Braunschweig, ``tools/game/bs3d/bs.net.xml`` (+ ``bs3d.rou.xml``);
- ``drt``: the DRT city, ``tools/game/DRT/osm.net.xml`` (its route files hold only DRT buses
  that name stops, no car trips: they would not weight the demand, and ``city.routes`` refuses
  them);
- ``ingolstadt``: ``tools/game/fkk_in/ingolstadt.net.xml.gz`` (+ ``fkk_in.rou.xml``);
- ``spreewald``: converted here from OpenStreetMap (``tools/game/racing/spreewaldring.osm``) with
  ``swarmcity city import``.

Per network it prints the window efficiency (after 300 s) against its bound eta_max, the
traffic-map Spearman Q_heat, the road area ever observed, each drone's spread (RMS distance
from its mean position), the closest approach of two airborne drones and SUMO's teleports, and
the run's warnings (swarmcity/health.py). The targets of issue 16: Spearman >= 0.5,
eta >= eta_max / 4, road observed >= 0.5, no pair under 1 m.

Each run is a separate ``swarmcity run`` process (libsumo: one SUMO per process); the figures
come from the log (``analysis``). Usage::

    python benchmarks/bench_networks.py [--duration 3600] [--seed 1] [--only bs,drt]
        [--markdown] [--keep DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _game() -> Path:
    import sumo

    return Path(sumo.__file__).resolve().parent / "tools" / "game"


def networks(work: Path) -> list[tuple[str, Path, Path | None]]:
    """(label, net, routes or None) of every benchmark network (spreewald converted into
    ``work``)."""
    g = _game()
    osm_dir = work / "spreewald"
    if not (osm_dir / "city.net.xml").is_file():
        proc = subprocess.run(
            [sys.executable, "-m", "bridge.cli", "city", "import",
             str(g / "racing" / "spreewaldring.osm"), "--out", str(osm_dir)],
            capture_output=True, text=True, cwd=ROOT,
        )  # fmt: skip
        if proc.returncode != 0:
            raise SystemExit(f"city import failed:\n{proc.stdout}\n{proc.stderr}")
    bs, drt, ing = g / "bs3d", g / "DRT", g / "fkk_in"
    return [
        ("bs", bs / "bs.net.xml", None),
        ("bs+routes", bs / "bs.net.xml", bs / "bs3d.rou.xml"),
        ("drt", drt / "osm.net.xml", None),
        ("ingolstadt", ing / "ingolstadt.net.xml.gz", None),
        ("ingolstadt+routes", ing / "ingolstadt.net.xml.gz", ing / "fkk_in.rou.xml"),
        ("spreewald (osm)", osm_dir / "city.net.xml", None),
    ]


def fly(net: Path, routes: Path | None, out: Path, duration_s: float, seed: int) -> float:
    """One ``swarmcity run`` on ``net``; returns the wall seconds."""
    cmd = [sys.executable, "-m", "bridge.cli", "run", "--net", str(net), "--out", str(out),
           "--duration", str(duration_s), "--seed", str(seed), "--no-progress",
           "--set", "log.decisions=false", "--set", "log.scene_period_s=10"]  # fmt: skip
    if routes is not None:
        cmd += ["--routes", str(routes)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"run failed on {net}:\n{proc.stdout}\n{proc.stderr}")
    return time.perf_counter() - t0


def figures(log: Path) -> dict[str, object]:
    """The benchmark's figures of one log."""
    from analysis.loader import load_log
    from analysis.report import compute_report

    d = load_log(log)
    rep = compute_report(d, age=False)
    c, h = rep["cars"], rep["health"]
    eta, bound = c["eta_mean"], c["eta_max"]
    return {
        "eta": eta,
        "eta_max": bound,
        "eta_ratio": eta / bound if eta is not None and bound else None,
        "spearman": c["heat"]["q_heat"],
        "road_observed": h.get("road_observed_fraction"),
        "spread_m": h.get("drone_spread_m", []),
        "min_sep_m": h.get("min_separation_m"),
        "under_1m": h.get("pairs_under_1m"),
        "under_rs_s": rep["operations"]["time_under_safety_s"],
        "t_end_s": float(d.t_s[-1]) if len(d.t_s) else None,
        "teleports": h.get("teleports"),
        "warnings": h.get("warnings", []),
    }


def _f(v: object, nd: int = 3) -> str:
    return "–" if v is None else f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--only", default="", help="comma-separated labels, e.g. drt,bs+routes (default: all)"
    )
    ap.add_argument("--markdown", action="store_true", help="also print a docs/results.md table")
    ap.add_argument("--keep", metavar="DIR", help="keep the logs in DIR")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        only = {s.strip() for s in args.only.split(",") if s.strip()}
        rows = []
        for label, net, routes in networks(work):
            if only and label not in only and label.split()[0] not in only:
                continue
            out = work / f"{label.split()[0].replace('+', '_')}.mcap"
            wall = fly(net, routes, out, args.duration, args.seed)
            f = figures(out)
            rows.append((label, f))
            spread = " ".join(_f(v, 0) for v in f["spread_m"])  # type: ignore[attr-defined]
            print(
                f"{label:18s} eta {_f(f['eta'])} / bound {_f(f['eta_max'])} "
                f"(ratio {_f(f['eta_ratio'], 2)})  Spearman {_f(f['spearman'], 2)}  "
                f"road observed {_f(f['road_observed'], 2)}  closest {_f(f['min_sep_m'], 2)} m "
                f"(under 1 m: {f['under_1m']}; under R_s {_f(f['under_rs_s'], 1)} s)  "
                f"teleports {f['teleports']}  wall {wall:.0f} s",
                flush=True,
            )
            print(f"{'':18s} spread per drone, m: {spread}")
            for w in f["warnings"]:  # type: ignore[attr-defined]
                print(f"{'':18s} warning: {w}")
    if args.markdown:
        print()
        print("| network | η | η_max | η/η_max | Spearman | road observed | drone spread, m "
              "(min–max) | closest, m | instants < 1 m | time < R_s, s | teleports |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for label, f in rows:
            sp = [v for v in f["spread_m"] if v is not None]  # type: ignore[attr-defined]
            rng = f"{min(sp):.0f}–{max(sp):.0f}" if sp else "–"
            print(
                f"| {label} | {_f(f['eta'])} | {_f(f['eta_max'])} | {_f(f['eta_ratio'], 2)} | "
                f"{_f(f['spearman'], 2)} | {_f(f['road_observed'], 2)} | {rng} | "
                f"{_f(f['min_sep_m'], 2)} | {f['under_1m']} | {_f(f['under_rs_s'], 1)} | "
                f"{f['teleports']} |"
            )


if __name__ == "__main__":
    main()
