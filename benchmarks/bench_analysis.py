"""Offline analysis cost, side by side with a plain read of the same log.

Measures, on one log (a one-hour traffic log: ``swarmcity run scenarios/traffic.toml --out
/tmp/traffic-1h.mcap``):

- ``plain read``: every message of the file read with the ``mcap`` library's reader
  (``make_reader(f).iter_messages()``), nothing decoded: the floor any analysis pays;
- ``report``: what ``swarmcity report LOG`` does (load the log, compute every metric, format);
- ``map``: what ``swarmcity map LOG --out x.png`` does (load, compute the map, draw, save);

each ``--repeat`` times, interleaved, in this process (imports and numba compilation done
once beforehand), and prints the best wall time and its CPU time, and the ratios to the plain
read, with the machine's load averages before and after (on a shared machine the wall times
grow with the load; the interleaved ratios much less). Then ``compare`` over ``--compare-n``
logs (copies of the log under different names: hard links where possible; say so when you quote
the figure) is run twice with an empty cache: the first time computes every report in parallel,
the second reads the cache.

Usage::

    python benchmarks/bench_analysis.py /tmp/traffic-1h.mcap [--repeat 3] [--compare-n 20]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def _load() -> str:
    """The machine's load averages (1, 5, 15 min): figures taken on a busy machine say so."""
    try:
        return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "load average unknown"


def plain_read(path: Path) -> int:
    """Every message of ``path`` with the mcap reader (nothing decoded); returns the count."""
    from mcap.reader import make_reader

    n = 0
    with open(path, "rb") as f:
        for _schema, _channel, _message in make_reader(f).iter_messages():
            n += 1
    return n


def report(path: Path) -> str:
    """``swarmcity report LOG``: load, compute, format."""
    from analysis.loader import load_log
    from analysis.report import compute_report, format_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return format_report(compute_report(load_log(path)))


def draw_map(path: Path, out: Path) -> str:
    """``swarmcity map LOG --out OUT`` with the default kind of the log's task."""
    from analysis.cli import DEFAULT_MAP
    from analysis.loader import load_log
    from analysis.maps import draw_map as draw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = load_log(path)
        return draw(d, DEFAULT_MAP.get(d.run.task, "traffic"), out)


def _copies(path: Path, n: int, into: Path) -> tuple[list[Path], str]:
    out, how = [], "hard links"
    for i in range(n):
        dst = into / f"{path.stem}-copy{i:03d}.mcap"
        try:
            os.link(path, dst)
        except OSError:
            shutil.copyfile(path, dst)
            how = "copies"
        out.append(dst)
    return out, how


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("log", type=Path, help="the log to measure (a one-hour traffic log)")
    ap.add_argument("--repeat", type=int, default=3, help="measurements of each (best is kept)")
    ap.add_argument(
        "--compare-n", type=int, default=20, help="logs for the compare timing (0: skip)"
    )
    ap.add_argument("--workers", type=int, default=None, help="compare workers (default: cores)")
    args = ap.parse_args(argv)
    if not args.log.is_file():
        ap.error(f"{args.log}: no such log file")
    size_mb = args.log.stat().st_size / 1e6
    print(f"log {args.log} ({size_mb:.1f} MB), {os.cpu_count()} cores, {_load()}")
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "map.png"
        n_msgs = plain_read(args.log)  # warm the page cache and the imports
        report(args.log)  # numba compilation, imports
        draw_map(args.log, png)
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.repeat):
            for name, fn in (
                ("plain read", lambda: plain_read(args.log)),
                ("report", lambda: report(args.log)),
                ("map", lambda: draw_map(args.log, png)),
            ):
                w, c = _timed(fn)
                if name not in best or w < best[name][0]:
                    best[name] = (w, c)
        base_w, base_c = best["plain read"]
        print(f"{'':12s} {'wall s':>8s} {'cpu s':>8s} {'x read (wall)':>14s} {'x read (cpu)':>13s}")
        for name, (w, c) in best.items():
            print(f"{name:12s} {w:8.2f} {c:8.2f} {w / base_w:14.2f} {c / base_c:13.2f}")
        print(f"(plain read: {n_msgs} messages; best of {args.repeat}, interleaved; {_load()})")
        if args.compare_n > 0:
            from analysis.summaries import log_summaries

            logs, how = _copies(args.log, args.compare_n, Path(tmp))
            os.environ["SWARMCITY_CACHE"] = str(Path(tmp) / "cache")
            t0 = time.perf_counter()
            log_summaries(logs, workers=args.workers)
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            again = log_summaries(logs, workers=args.workers)
            second = time.perf_counter() - t0
            assert all(s.cached for s in again)
            print(
                f"compare over {len(logs)} logs ({how} of this log under different names): "
                f"first {first:.1f} s, second (cached) {second:.2f} s = "
                f"{100 * second / first:.1f} % of the first"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
