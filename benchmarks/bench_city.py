"""Benchmark of the city: network build (uncached) and one simulated hour of SUMO.

Prints wall seconds for: the netconvert build without cache, SUMO alone with 150 cars, and
150 cars + pedestrians (each SUMO run in its own subprocess: libsumo allows one per process).

    .venv/bin/python benchmarks/bench_city.py [--hours 1.0]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RUN = """
import json, sys, time
from city.config import load_city_settings
from city.model import load_city
from bridge.traffic.live import LiveSumo
peds = sys.argv[1] == "1"; hours = float(sys.argv[2]); cache = sys.argv[3]
city = load_city(load_city_settings({"city": {"cache_dir": cache},
                                     "pedestrians": {"enabled": peds}}))
t0 = time.perf_counter()
src = LiveSumo(city, seed=1)
n = 0; cars = 0; walkers = 0
while src.step_s * (n + 1) <= hours * 3600:
    f = src.advance(src.step_s * (n + 1)); n += 1
    cars = max(cars, f.n_vehicles); walkers = max(walkers, f.n_persons)
wall = time.perf_counter() - t0
src.close()
print(json.dumps(dict(wall=wall, steps=n, cars=cars, walkers=walkers, tele=src.teleports_total)))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours per run")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from city.build import build_layout_net
    from city.layout import swarmcity_layout

    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        res = build_layout_net(swarmcity_layout(), cache, force=True)
        print(
            f"network build (uncached, netconvert): {time.perf_counter() - t0:6.2f} s "
            f"(netconvert alone {res.seconds:.2f} s)"
        )
        for peds, label in ((False, "150 cars"), (True, "150 cars + pedestrians")):
            proc = subprocess.run(
                [sys.executable, "-c", RUN, "1" if peds else "0", str(args.hours), cache],
                capture_output=True,
                text=True,
                cwd=ROOT,
                check=True,
            )
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            print(
                f"SUMO {args.hours:g} h, {label:24s}: {r['wall']:6.2f} s wall "
                f"({r['steps']} steps, max {r['cars']} cars, max {r['walkers']} walkers, "
                f"{r['tele']} teleports)"
            )


if __name__ == "__main__":
    main()
