"""Benchmark of loading the city from a warm build cache (network, rasters, bases, environment).

The city is built once into a temporary cache (netconvert), then loaded ``--repeat`` times from
it; prints the wall seconds of each load and the best. This was a test with a 3 s limit
(``test_rasters_are_fast``); wall time belongs here, not in the suite.

    .venv/bin/python benchmarks/bench_rasters.py [--repeat 5] [--cache DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from city.config import load_city_settings
from city.model import load_city


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="warm loads to time (default 5)")
    ap.add_argument("--cache", type=Path, default=None, help="build cache folder (default: a temp)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or Path(tmp)
        settings = load_city_settings({"city": {"cache_dir": str(cache)}})
        t0 = time.perf_counter()
        load_city(settings)
        print(f"first load (build if not cached): {time.perf_counter() - t0:6.2f} s")
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            load_city(settings)
            times.append(time.perf_counter() - t0)
        print("warm loads:", " ".join(f"{t:.2f}" for t in times), "s")
        print(f"best warm load: {min(times):.2f} s (the former test's limit was 3.0 s)")


if __name__ == "__main__":
    main()
