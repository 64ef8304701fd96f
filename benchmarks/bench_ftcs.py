"""One FTCS step of one map (swarmcity.pheromone): milliseconds per step, with the fused means.

Maps whose flyable area is a disc covering all of the map or a quarter of it (as a real city's
area covers a part of its bounding box), at the 800 m city's size (400 x 400) and the DRT city's
(1320 x 1672). The kernel computes each row only over its span (``FtcsOperator.spans``), so the
quarter-area maps should cost about a quarter. Run on an idle machine:

    NUMBA_NUM_THREADS=1 python benchmarks/bench_ftcs.py [--steps 20] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmcity import pheromone as ph


def ms_per_step(nx: int, ny: int, area_share: float, steps: int, repeat: int) -> float:
    """Best of ``repeat`` means over ``steps`` steps, ms; D = 1 m²/s, dl 2 m, T_b 0.5 s."""
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[:nx, :ny]
    r2 = area_share * nx * ny / np.pi
    area = (xx - ny / 2) ** 2 + (yy - nx / 2) ** 2 < r2
    if area_share >= 1.0:
        area[:] = True
    op = ph.FtcsOperator(*ph.face_diffusion(np.where(area, 1.0, 0.0)), 2.0, 0.5, 1, rho_1_s=0.01)
    phi = np.where(area, 0.5 + rng.random((nx, ny)), 0.0)
    src = np.where(area & (rng.random((nx, ny)) < 0.01), 1.0, 0.0)
    means = np.zeros((nx // 8, ny // 8))
    spans = op.spans(area)
    op.advance(phi, src, 8, means, spans)  # compile
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(steps):
            op.advance(phi, src, 8, means, spans)
        best = min(best, (time.perf_counter() - t0) / steps * 1e3)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20, help="steps per timing (default 20)")
    ap.add_argument("--repeat", type=int, default=5, help="timings, the best is kept (default 5)")
    a = ap.parse_args()
    print(f"{'map':>12} {'area':>6} {'ms/step':>8} {'ns/cell':>8}")
    for nx, ny in ((400, 400), (1320, 1672)):
        for share in (1.0, 0.25):
            ms = ms_per_step(nx, ny, share, a.steps, a.repeat)
            print(f"{nx:>5} x {ny:<5} {share:>6.0%} {ms:>8.2f} {ms * 1e6 / (nx * ny):>8.1f}")


if __name__ == "__main__":
    main()
