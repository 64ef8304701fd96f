"""Size and cost of a one-hour log at the default LogSettings.

Writes a synthetic 1-hour run (10 drones, 150 cars, 300 walking persons, three 400 x 400 pheromone
layers, three truth environment fields, a 30 s metrics window, a few events and decisions) and
prints the wall time spent inside the writer (total and per epoch), the file size, and the size per
topic (uncompressed). Usage::

    .venv/bin/python benchmarks/bench_log.py [--duration-s 3600] [--out /tmp/bench.mcap]
        [--set maps_period_s=30 ...]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict

import numpy as np

from bridge.log import topics as T
from bridge.log.reader import LogReader
from bridge.log.settings import LogSettings
from bridge.log.writer import LogWriter
from bridge.traffic.protocol import TrafficFrame
from swarmcity.config import apply_overrides, from_mapping
from swarmcity.grid import GridGeometry

N_DRONES, N_CARS, N_PEDS = 10, 150, 300
GEO = GridGeometry((0.0, 0.0), 2.0, (400, 400))
EPOCH_S = 0.5


def smooth_field(rng: np.random.Generator, k: int = 12) -> np.ndarray:
    """(400, 400) smooth random field: bilinear upsampling of a k x k random grid."""
    coarse = rng.random((k, k))
    x = np.linspace(0, k - 1, GEO.shape[0])
    i0 = np.clip(x.astype(int), 0, k - 2)
    f = x - i0
    rows = coarse[i0] * (1 - f)[:, None] + coarse[i0 + 1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "swarmcity_bench.mcap"))
    ap.add_argument("--set", action="append", default=[], help="LogSettings field=value")
    args = ap.parse_args()
    settings = from_mapping(LogSettings, apply_overrides({}, args.set), source="--set")
    rng = np.random.default_rng(0)

    cars = rng.random((N_CARS, 2)) * 800
    car_v = rng.normal(size=(N_CARS, 2)) * 8
    peds = rng.random((N_PEDS, 2)) * 800
    drones = rng.random((N_DRONES, 2)) * 800
    car_ids = tuple(f"flow_{i // 10}.{i % 10}" for i in range(N_CARS))
    car_type = tuple(rng.choice(["passenger", "bus", "truck", "motorcycle"], N_CARS).tolist())
    car_col = rng.integers(0, 256, (N_CARS, 3)).astype(np.uint8)
    ped_ids = tuple(f"ped{i}" for i in range(N_PEDS))
    layers0 = {
        ("traffic", "L1"): smooth_field(rng),
        ("traffic", "L2"): smooth_field(rng, 40),
        ("environment", "P"): smooth_field(rng),
    }
    env0 = {f: smooth_field(rng, 6) * 10 + 15 for f in T.ENV_FIELDS}
    run = T.RunInfo(seed=0, strategy="bbsva", task="traffic", duration_s=args.duration_s)
    city = T.CityInfo("bench", (0, 0, 800, 800), ((200, 200), (600, 200), (400, 400)), GEO)

    n_epochs = round(args.duration_s / EPOCH_S) + 1
    t_write: dict[str, float] = defaultdict(float)
    wall0 = time.perf_counter()
    with LogWriter(args.out, settings, run, city) as log:
        for k in range(n_epochs):
            t = k * EPOCH_S
            cars += car_v * EPOCH_S
            car_v[(cars < 0).any(1) | (cars > 800).any(1)] *= -1
            peds += rng.normal(size=peds.shape) * 0.7
            drones += rng.normal(size=drones.shape) * 2.5
            frame = T.quantise_frame(
                TrafficFrame(
                    t,
                    car_ids,
                    cars.copy(),
                    car_type,
                    car_col,
                    rng.random(N_CARS) * 3,
                    ped_ids,
                    peds.copy(),
                    0,
                )
            )
            state = T.SwarmState(
                t,
                np.arange(N_DRONES),
                drones.copy(),
                drones + rng.normal(size=drones.shape),
                rng.normal(size=(N_DRONES, 2)) * 5,
                np.zeros(N_DRONES, int),
                np.full(N_DRONES, 1.0 - t / 7200),
                rng.integers(0, 50, (N_DRONES, 2)),
                ("traffic",) * N_DRONES,
                np.ones(N_DRONES, bool),
            )
            nd = 4
            det = T.Detections(
                t,
                rng.integers(0, N_DRONES, nd),
                ("car",) * nd,
                car_ids[:nd],
                car_type[:nd],
                car_col[:nd],
                cars[:nd].copy(),
                cars[:nd] + 0.1,
            )
            samples = T.EnvironmentSamples(
                t,
                np.arange(N_DRONES),
                drones.copy(),
                rng.random(N_DRONES) + 20,
                rng.random(N_DRONES) + 50,
                rng.random(N_DRONES) + 10,
            )
            c0 = time.perf_counter()
            log.write_traffic(frame)
            c1 = time.perf_counter()
            log.write_state(state)
            c2 = time.perf_counter()
            log.write_detections(det)
            log.write_env_samples(samples)
            c3 = time.perf_counter()
            t_write["traffic"] += c1 - c0
            t_write["state+scene"] += c2 - c1
            t_write["detections+samples"] += c3 - c2
            if log.due("maps", t):
                layers = {
                    key: v * (1 + 0.1 * np.sin(t / 100 + i)) + 0.01 * t
                    for i, (key, v) in enumerate(layers0.items())
                }
                c0 = time.perf_counter()
                log.write_maps(t, layers, GEO)
                t_write["maps"] += time.perf_counter() - c0
            if log.due("truth_env", t):
                fields = {f: v + np.sin(t / 600) for f, v in env0.items()}
                c0 = time.perf_counter()
                log.write_truth_env(t, fields, GEO)
                t_write["truth_env"] += time.perf_counter() - c0
            c0 = time.perf_counter()
            if k % 60 == 59:
                log.write_metrics(T.MetricsWindow(t, k // 60, t - 30, t, {"eta_cars": 0.25}))
            if k % 3 == 0:
                d = k % N_DRONES
                log.write_event(T.Event(t, "avoidance", d, {"other": (d + 1) % N_DRONES}))
                log.write_decision(
                    T.Decision(
                        t,
                        d,
                        "traffic",
                        (1, 2),
                        (2, 2),
                        rng.integers(0, 50, (8, 2)),
                        rng.random((6, 8)),
                        rng.random(6),
                        rng.random(8),
                        3,
                        False,
                    )
                )
            t_write["metrics+events+decisions"] += time.perf_counter() - c0
        c0 = time.perf_counter()
        log.write_final_map(t, "traffic", "S2", layers0[("traffic", "L2")], GEO)
    t_write["final+finish"] += time.perf_counter() - c0
    wall = time.perf_counter() - wall0
    size = os.path.getsize(args.out)

    per_topic: dict[str, int] = defaultdict(int)
    with LogReader(args.out) as r:
        counts = r.topics()
        for m in r._seeking.iter_messages():  # type: ignore[union-attr]
            per_topic[m[1].topic] += len(m[2].data)

    total_write = sum(t_write.values())
    print(f"simulated {args.duration_s:.0f} s, {n_epochs} epochs; settings: {settings}")
    print(
        f"file: {args.out}  size {size / 1e6:.1f} MB "
        f"({size / 1e6 * 3600 / max(args.duration_s, 1):.1f} MB per simulated hour)"
    )
    print(
        f"wall time total {wall:.1f} s (incl. synthetic data); inside the writer "
        f"{total_write:.1f} s = {1e3 * total_write / n_epochs:.2f} ms per epoch"
    )
    for key, v in sorted(t_write.items(), key=lambda kv: -kv[1]):
        print(f"  {key:28s} {v:7.2f} s  {1e3 * v / n_epochs:6.3f} ms/epoch")
    print("uncompressed bytes by topic:")
    for topic, nbytes in sorted(per_topic.items(), key=lambda kv: -kv[1]):
        print(f"  {topic:36s} {counts[topic]:7d} msgs  {nbytes / 1e6:8.1f} MB")


if __name__ == "__main__":
    main()
