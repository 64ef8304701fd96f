"""Guard for refactoring and speed work: the same runs give logs equal in content.

``write DIR`` runs the reference set into ``DIR`` (each a separate ``swarmcity run`` process):
traffic 600 s, pedestrians 600 s, environment 600 s, the plain-area surveillance scenario, a
replay of the traffic log, ``--drones 0`` 600 s, and one full hour of traffic (battery returns,
queues and exchanges). ``compare A B`` compares every log of ``A`` with the one of the same name
in ``B`` message by message: topic, log_time, publish_time, sequence, and the payload (protobuf
bytes equal; JSON decoded and compared value by value, ints and floats kept apart), plus channels,
schemas, metadata and attachments. The wall-clock fields of ``/run/end`` and of the
``run_start`` event and the software versions in the metadata are ignored (they differ from
run to run by nature); paths that name the log's own folder are compared as ``{dir}``.

Usage::

    python benchmarks/guard_logs.py write /tmp/ref          # before the change
    python benchmarks/guard_logs.py write /tmp/new          # after it
    python benchmarks/guard_logs.py compare /tmp/ref /tmp/new [--max-diffs 5]

Exit status 0 when every log is equal in content, 1 otherwise (the first differences printed).
``--only NAME`` (repeatable) limits ``write`` to some runs, e.g. ``--only hour``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import orjson
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
S = ROOT / "scenarios"

#: name -> arguments of ``swarmcity run`` (the replay reads ``traffic.mcap`` of the same folder).
RUNS: dict[str, list[str]] = {
    "traffic": [str(S / "traffic.toml"), "--duration", "600", "--seed", "1"],
    "pedestrians": [str(S / "pedestrians.toml"), "--duration", "600", "--seed", "2"],
    "environment": [str(S / "environment.toml"), "--duration", "600", "--seed", "3"],
    "surveillance": [str(S / "surveillance.toml"), "--seed", "4"],
    "replay": [
        str(S / "traffic.toml"),
        "--duration",
        "600",
        "--seed",
        "5",
        "--strategy",
        "bbsva",
        "--set",
        "run.traffic_source=replay",
        "--set",
        "run.replay_log={dir}/traffic.mcap",
    ],
    "drones0": [str(S / "traffic.toml"), "--duration", "600", "--seed", "6", "--drones", "0"],
    "hour": [str(S / "traffic.toml"), "--duration", "3600", "--seed", "1"],
}

#: Fields that legitimately differ between two runs of the same scenario.
VOLATILE = {"wall_s", "wall_time_unix_s", "software"}


def write(out: Path, only: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, args in RUNS.items():
        if only and name not in only:
            continue
        argv = [a.format(dir=out) for a in args]
        t0 = time.perf_counter()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "bridge.cli",
                "run",
                *argv,
                "--no-progress",
                "--out",
                str(out / f"{name}.mcap"),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        if proc.returncode != 0:
            raise SystemExit(f"{name}: run failed\n{proc.stdout}\n{proc.stderr}")
        print(f"{name:13s} {time.perf_counter() - t0:6.1f} s  {out / (name + '.mcap')}")


def _strip(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _typed(value: Any) -> Any:
    """JSON value with ints and floats told apart (1 != 1.0 for this guard)."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v) for v in value]
    if isinstance(value, float):
        return ("f", value if value == value else "nan")
    return value


def _messages(path: Path) -> Iterator[tuple[Any, Any, Any]]:
    with open(path, "rb") as fh:
        yield from make_reader(fh).iter_messages(log_time_order=True)


def _payload(schema: Any, data: bytes, topic: str, root: bytes) -> Any:
    if schema is not None and schema.encoding == "jsonschema":
        doc = orjson.loads(bytes(data).replace(root, b"{dir}"))
        return _typed(_strip(doc) if topic in ("/run/end", "/events") else doc)
    return bytes(data)


def _meta(reader: Any, root: str) -> dict[str, dict[str, str]]:
    return {
        m.name: {k: v.replace(root, "{dir}") for k, v in m.metadata.items()}
        for m in reader.iter_metadata()
    }


def compare_one(a: Path, b: Path, max_diffs: int) -> list[str]:
    """Differences between two logs (at most ``max_diffs``); paths inside the logs that name
    their own folder are compared as ``{dir}``."""
    diffs: list[str] = []
    root_a, root_b = str(a.parent), str(b.parent)
    with open(a, "rb") as fa, open(b, "rb") as fb:
        ra, rb = make_reader(fa), make_reader(fb)
        ma, mb = _meta(ra, root_a), _meta(rb, root_b)
        for k in sorted(set(ma) | set(mb)):
            va = {x: y for x, y in ma.get(k, {}).items() if x not in VOLATILE}
            vb = {x: y for x, y in mb.get(k, {}).items() if x not in VOLATILE}
            if va != vb:
                keys = sorted(x for x in set(va) | set(vb) if va.get(x) != vb.get(x))
                diffs.append(f"metadata {k!r} differs in {keys}")
        att_a = {
            x.name: bytes(x.data).replace(root_a.encode(), b"{dir}") for x in ra.iter_attachments()
        }
        att_b = {
            x.name: bytes(x.data).replace(root_b.encode(), b"{dir}") for x in rb.iter_attachments()
        }
        if att_a != att_b:
            diffs.append(f"attachments differ: {sorted(att_a)} vs {sorted(att_b)}")
    ia, ib = _messages(a), _messages(b)
    n = 0
    while len(diffs) < max_diffs:
        xa, xb = next(ia, None), next(ib, None)
        if xa is None and xb is None:
            break
        if xa is None or xb is None:
            diffs.append(f"message {n}: one log ends first ({'A' if xa is None else 'B'})")
            break
        (sa, ca, ma_), (sb, cb, mb_) = xa, xb
        where = f"message {n} ({ca.topic} t={ma_.log_time / 1e9:.3f} s)"
        if ca.topic != cb.topic or ma_.log_time != mb_.log_time:
            diffs.append(f"{where}: B has {cb.topic} at t={mb_.log_time / 1e9:.3f} s")
        elif (ma_.publish_time, ma_.sequence) != (mb_.publish_time, mb_.sequence):
            diffs.append(f"{where}: publish_time/sequence differ")
        elif (sa and sa.name, ca.message_encoding) != (sb and sb.name, cb.message_encoding):
            diffs.append(f"{where}: schema or encoding differs")
        elif _payload(sa, ma_.data, ca.topic, root_a.encode()) != _payload(
            sb, mb_.data, cb.topic, root_b.encode()
        ):
            diffs.append(f"{where}: payload differs")
        n += 1
    return diffs


def compare(a: Path, b: Path, max_diffs: int) -> int:
    bad = 0
    for pa in sorted(a.glob("*.mcap")):
        pb = b / pa.name
        if not pb.exists():
            print(f"{pa.name}: missing in {b}")
            bad += 1
            continue
        diffs = compare_one(pa, pb, max_diffs)
        print(f"{pa.name}: {'equal in content' if not diffs else 'DIFFERENT'}")
        for d in diffs:
            print(f"    {d}")
        bad += bool(diffs)
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="write the reference set of logs into DIR")
    w.add_argument("dir", type=Path)
    w.add_argument("--only", action="append", default=[], choices=sorted(RUNS))
    c = sub.add_parser("compare", help="compare the logs of two folders message by message")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--max-diffs", type=int, default=5)
    args = ap.parse_args()
    if args.cmd == "write":
        write(args.dir, args.only)
    else:
        sys.exit(compare(args.a, args.b, args.max_diffs))


if __name__ == "__main__":
    main()
