"""Build the SUMO network: layout -> plain XML (nodes, edges, types) -> netconvert, cached.

The cache key is the SHA-256 of every input (plain XML text, netconvert options, SUMO version),
so a build is deterministic and repeated builds take milliseconds. The cache directory is
``cache_dir`` if given, else ``$SWARMCITY_CACHE``, else ``~/.cache/swarmcity``.

Bring-your-own city: :func:`import_net` copies a user ``.net.xml`` into the cache by content hash
(the rest of the pipeline is the same as for the layout).
"""

from __future__ import annotations

import gzip
import hashlib
import itertools
import os
import shutil
import subprocess
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO
from xml.sax.saxutils import quoteattr

from city.layout import Layout, Street
from swarmcity.errors import CityBuildError, InputError

#: Edge types: lanes, speed (m/s), lane width (m), priority, allowed classes, sidewalk width (m).
EDGE_TYPES: dict[str, dict[str, str]] = {
    "arterial": {
        "numLanes": "2", "speed": "13.89", "width": "3.5", "priority": "3",
        "sidewalkWidth": "2.5",
    },
    "local": {
        "numLanes": "1", "speed": "11.11", "width": "3.5", "priority": "1",
        "sidewalkWidth": "2.0",
    },
    "footway": {
        "numLanes": "1", "speed": "2.78", "width": "3.0", "priority": "0",
        "allow": "pedestrian bicycle",
    },
}  # fmt: skip

NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--crossings.guess", "true",
    "--walkingareas", "true",
    "--no-turnarounds.tls", "true",
    "--junctions.corner-detail", "5",
    "--tls.default-type", "static",
    "--tls.cycle.time", "60",
    "--default.junctions.radius", "4",
    "--seed", "0",
    "--no-warnings", "true",
)  # fmt: skip


def cache_root(cache_dir: str | os.PathLike[str] = "") -> Path:
    """The build cache (created): ``cache_dir``, else $SWARMCITY_CACHE, else ~/.cache/swarmcity."""
    root = Path(cache_dir) if str(cache_dir) else None
    if root is None:
        env = os.environ.get("SWARMCITY_CACHE", "")
        root = Path(env) if env else Path.home() / ".cache" / "swarmcity"
    root = root.expanduser()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CityBuildError(f"cannot create the cache directory {root}: {exc}") from None
    return root


def sumo_binary(name: str) -> str:
    """Path of a SUMO tool (``netconvert``, ``netgenerate``, ``duarouter``, ``sumo``)."""
    try:
        import sumo

        path = Path(sumo.SUMO_HOME) / "bin" / name
        if path.exists():
            return str(path)
    except ImportError:  # pragma: no cover - eclipse-sumo is a dependency
        pass
    found = shutil.which(name)
    if not found:
        raise CityBuildError(f"SUMO tool '{name}' not found (install the eclipse-sumo wheel)")
    return found


def sumo_version() -> str:
    """Version string of the installed SUMO (part of the cache key)."""
    try:
        import sumo

        return str(getattr(sumo, "__version__", "unknown"))
    except ImportError:  # pragma: no cover
        return "unknown"


@dataclass(frozen=True)
class PlainXml:
    """Plain-XML network description: node, edge and type file texts."""

    nodes: str
    edges: str
    types: str

    def digest(self, options: tuple[str, ...]) -> str:
        h = hashlib.sha256()
        for part in (self.nodes, self.edges, self.types, " ".join(options), sumo_version()):
            h.update(part.encode())
            h.update(b"\0")
        return h.hexdigest()[:20]


def _node_id(x: float, y: float) -> str:
    return f"n{round(x * 10)}_{round(y * 10)}"


def _in_any(x: float, y: float, polys: tuple) -> bool:  # type: ignore[type-arg]
    for p in polys:
        if p[:, 0].min() <= x <= p[:, 0].max() and p[:, 1].min() <= y <= p[:, 1].max():
            return True
    return False


def _breakpoints(st: Street, streets: tuple[Street, ...]) -> list[tuple[float, float]]:
    """Points along ``st`` where it meets other streets (endpoints included), in order."""
    pts = {(st.x0, st.y0), (st.x1, st.y1)}
    horiz = st.y0 == st.y1
    for o in streets:
        if o is st:
            continue
        if horiz and o.x0 == o.x1:
            x, y = o.x0, st.y0
            ylo, yhi = sorted((o.y0, o.y1))
            xlo, xhi = sorted((st.x0, st.x1))
        elif not horiz and o.y0 == o.y1:
            x, y = st.x0, o.y0
            xlo, xhi = sorted((o.x0, o.x1))
            ylo, yhi = sorted((st.y0, st.y1))
            # o horizontal: its x range must contain st.x0; st's y range must contain o.y0
            if xlo - 1e-6 <= x <= xhi + 1e-6 and ylo - 1e-6 <= y <= yhi + 1e-6:
                pts.add((x, y))
            continue
        else:
            continue
        if ylo - 1e-6 <= y <= yhi + 1e-6 and xlo - 1e-6 <= x <= xhi + 1e-6:
            pts.add((x, y))
    key = (lambda p: p[0]) if horiz else (lambda p: p[1])
    return sorted(pts, key=key)


def layout_to_plain_xml(layout: Layout) -> PlainXml:
    """Nodes, edges and types of ``layout`` as plain-XML texts (deterministic ordering).

    Car streets become two directed edges (``e_<street>_<k>`` and ``-e_<street>_<k>``), footways
    one pedestrian edge. Junctions where two arterials cross, and every car junction of degree
    >= 3 inside a ``signalised`` polygon, get traffic lights.
    """
    nodes: dict[str, tuple[float, float]] = {}
    degree: dict[str, int] = {}
    arterial_count: dict[str, int] = {}
    edge_lines: list[str] = []
    for st in layout.streets:
        bps = _breakpoints(st, layout.streets)
        for k, (a, b) in enumerate(itertools.pairwise(bps)):
            na, nb = _node_id(*a), _node_id(*b)
            nodes[na], nodes[nb] = a, b
            eid = f"e_{st.name}_{k}"
            edge_lines.append(f'    <edge id="{eid}" from="{na}" to="{nb}" type="{st.kind}"/>')
            if st.kind != "footway":
                edge_lines.append(f'    <edge id="-{eid}" from="{nb}" to="{na}" type="{st.kind}"/>')
                for n in (na, nb):
                    degree[n] = degree.get(n, 0) + 1
            if st.kind == "arterial":
                for n in {na, nb}:
                    arterial_count.setdefault(n, 0)
        if st.kind == "arterial":
            for p in bps:
                n = _node_id(*p)
                arterial_count[n] = arterial_count.get(n, 0) + 1
    node_lines = []
    for nid in sorted(nodes):
        x, y = nodes[nid]
        tls = arterial_count.get(nid, 0) >= 2 or (
            degree.get(nid, 0) >= 3 and _in_any(x, y, layout.signalised)
        )
        kind = "traffic_light" if tls else "priority"
        node_lines.append(f'    <node id="{nid}" x="{x:.2f}" y="{y:.2f}" type="{kind}"/>')
    type_lines = []
    for tid, attrs in EDGE_TYPES.items():
        a = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
        type_lines.append(f'    <type id="{tid}" {a}/>')
    return PlainXml(
        nodes="<nodes>\n" + "\n".join(node_lines) + "\n</nodes>\n",
        edges="<edges>\n" + "\n".join(edge_lines) + "\n</edges>\n",
        types="<types>\n" + "\n".join(type_lines) + "\n</types>\n",
    )


@dataclass(frozen=True)
class BuildResult:
    """Where a built network is, and how long netconvert took (0 when cached)."""

    net_file: Path
    directory: Path
    digest: str
    seconds: float
    cached: bool


def build_layout_net(
    layout: Layout, cache_dir: str | os.PathLike[str] = "", force: bool = False
) -> BuildResult:
    """Write the plain XML of ``layout``, run netconvert once per input hash, return the net."""
    plain = layout_to_plain_xml(layout)
    digest = plain.digest(NETCONVERT_OPTIONS)
    out = cache_root(cache_dir) / f"net-{digest}"
    net = out / "city.net.xml"
    if net.exists() and not force:
        return BuildResult(net, out, digest, 0.0, True)
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / "city.nod.xml").write_text(plain.nodes)
    (tmp / "city.edg.xml").write_text(plain.edges)
    (tmp / "city.typ.xml").write_text(plain.types)
    cmd = [
        sumo_binary("netconvert"),
        "--node-files", str(tmp / "city.nod.xml"),
        "--edge-files", str(tmp / "city.edg.xml"),
        "--type-files", str(tmp / "city.typ.xml"),
        "--output-file", str(tmp / "city.net.xml"),
        *NETCONVERT_OPTIONS,
    ]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0 or not (tmp / "city.net.xml").exists():
        msg = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise CityBuildError(f"netconvert failed (exit {proc.returncode}): " + " | ".join(msg))
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return BuildResult(net, out, digest, seconds, False)


def file_digest(path: Path) -> str:
    """SHA-256 (first 20 hex digits) of a file's bytes (of its content, if it is gzipped)."""
    h = hashlib.sha256()
    with _open_maybe_gzip(path) as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:20]


_GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: Path) -> bool:
    """Whether ``path`` starts with the gzip magic bytes (SUMO reads ``.net.xml.gz`` directly)."""
    with open(path, "rb") as fh:
        return fh.read(2) == _GZIP_MAGIC


def _open_maybe_gzip(path: Path) -> BinaryIO:
    return gzip.open(path, "rb") if is_gzip(path) else open(path, "rb")


def import_net(
    net_path: str | os.PathLike[str], cache_dir: str | os.PathLike[str] = ""
) -> BuildResult:
    """Bring-your-own city: check a user ``.net.xml`` (or ``.net.xml.gz``) and copy it into the
    cache by content (a gzipped network is stored decompressed, so both give the same digest)."""
    src = Path(net_path).expanduser()
    if not src.is_file():
        raise InputError(
            f"city.net: network file {src} not found (expected a SUMO .net.xml or .net.xml.gz)"
        )
    try:
        with _open_maybe_gzip(src) as fh:
            head = fh.read(4000).decode(errors="replace")
        digest = file_digest(src)
    except (OSError, EOFError, zlib.error) as exc:
        raise InputError(f"city.net: cannot read {src}: {exc}") from None
    if "<net" not in head:
        raise InputError(f"city.net: {src} is not a SUMO network (no <net> element)")
    out = cache_root(cache_dir) / f"usernet-{digest}"
    net = out / "city.net.xml"
    if net.exists():
        return BuildResult(net, out, digest, 0.0, True)
    out.mkdir(parents=True, exist_ok=True)
    tmp = net.with_name(f"city.net.xml.tmp{os.getpid()}")
    try:
        with _open_maybe_gzip(src) as fin, open(tmp, "wb") as fout:
            shutil.copyfileobj(fin, fout)
    except (OSError, EOFError, zlib.error) as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(f"city.net: cannot read {src}: {exc}") from None
    tmp.replace(net)
    return BuildResult(net, out, digest, 0.0, False)
