"""The live view: a real Foxglove WebSocket client (``foxglove.websocket.v1``, via ``websockets``)
receives the run on the log's own topics, and decodes them with the schemas the server advertised.

In-process tests drive a LogWriter mirrored to a LiveServer on a free port (no SUMO); the end-to-end
test starts ``swarmcity run --live`` (real SUMO) in a subprocess and connects to it.
"""

from __future__ import annotations

import base64
import json
import re
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from bridge.cosim.live import LiveServer, Pacer, is_static, parse_endpoint
from bridge.log import topics as T
from bridge.log.geo import log_writer, street_codes
from swarmcity.errors import ConfigError, InputError
from swarmcity.grid import GridGeometry

ROOT = Path(__file__).resolve().parents[2]
#: The Foxglove WebSocket protocol v1. foxglove-sdk's server names it ``foxglove.sdk.v1`` (the same
#: protocol as ``foxglove.websocket.v1``, renamed; the SDK accepts only the new name). The client
#: offers both, as the Foxglove app and Lichtblick do.
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


class Client:
    """A minimal Foxglove WebSocket protocol v1 client."""

    def __init__(self, url: str) -> None:
        conn = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10, proxy=None)  # type: ignore[arg-type]
        self.ws = conn.__enter__()  # closed by close()
        assert self.ws.subprotocol in SUBPROTOCOLS
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._by_sub: dict[int, str] = {}
        self._next_sub = 1
        self.server_info: dict[str, Any] = {}

    def _handle_text(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch
        elif msg["op"] == "unadvertise":
            gone = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}

    def pump(self, until: Any, timeout_s: float = 30.0) -> list[tuple[str, int, bytes]]:
        """Receive until ``until(received)`` is true; returns (topic, log_time_ns, payload)."""
        got: list[tuple[str, int, bytes]] = []
        end = time.monotonic() + timeout_s
        while not until(got):
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(frame, str):
                self._handle_text(frame)
            elif frame[0] == 0x01:  # MessageData: u8 op, u32 subscription, u64 time, payload
                sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                got.append((self._by_sub[sub], t_ns, bytes(frame[13:])))
        return got

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for t in topics:
            sid = self._next_sub
            self._next_sub += 1
            self._by_sub[sid] = t
            subs.append({"id": sid, "channelId": self.channels[t]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def decode(self, topic: str, payload: bytes) -> Any:
        """Decode with the advertised schema: protobuf (FileDescriptorSet) or JSON Schema."""
        ch = self.channels[topic]
        if ch["encoding"] == "protobuf":
            assert ch["schemaEncoding"] == "protobuf"
            fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
            pool = descriptor_pool.DescriptorPool()
            for fd in fds.file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
            return cls.FromString(payload)
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        obj = json.loads(payload)
        jsonschema.validate(obj, json.loads(ch["schema"]))
        return obj

    def close(self) -> None:
        self.ws.close()


def _state(t_s: float, n: int = 3) -> T.SwarmState:
    rng = np.random.default_rng(round(t_s * 10))
    return T.SwarmState(
        t_s, np.arange(n), rng.random((n, 2)) * 50, rng.random((n, 2)) * 50,
        np.zeros((n, 2)), np.zeros(n, dtype=np.int64), np.ones(n),
        np.zeros((n, 2), dtype=np.int64), ("traffic",) * n, np.ones(n, dtype=bool),
    )  # fmt: skip


def _log_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as fh:
        for _s, ch, m in make_reader(fh).iter_messages():
            out.setdefault(ch.topic, []).append((m.log_time, m.data))
    return out


# --- units ------------------------------------------------------------------------------------


def test_parse_endpoint() -> None:
    assert parse_endpoint("8765") == ("127.0.0.1", 8765)
    assert parse_endpoint("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_endpoint("[::1]:9000") == ("::1", 9000)
    for bad in ("eighty", "host:", "70000"):
        with pytest.raises(ConfigError, match="--live"):
            parse_endpoint(bad)


def test_pacer_holds_simulated_time_to_the_wall_clock() -> None:
    with pytest.raises(ConfigError, match="--realtime"):
        Pacer(0)
    p = Pacer(100.0)  # 100 simulated s per wall s
    t0 = time.perf_counter()
    p.wait(0.0)
    p.wait(10.0)  # must not return before 0.1 wall s
    assert time.perf_counter() - t0 >= 0.1 - 1e-3


def test_pacer_restarts_after_a_stall_instead_of_racing_to_catch_up() -> None:
    p = Pacer(100.0)
    p.max_lag_s = 0.05
    p.wait(0.0)
    time.sleep(0.2)  # a stall: 20 simulated s worth of wall time, spent on 1 simulated s
    p.wait(1.0)  # 0.19 s behind: the pace restarts here
    t1 = time.perf_counter()
    p.wait(11.0)  # 10 simulated s after the restart: at least 0.1 wall s (no catch-up burst)
    assert time.perf_counter() - t1 >= 0.1 - 1e-3


def test_static_topics() -> None:
    assert is_static(T.GEO_BASES) and is_static(T.GRID_SCALE)
    assert is_static(T.topic_map("traffic", "L1")) and is_static(T.topic_truth_env("humidity"))
    assert not is_static(T.SCENE) and not is_static(T.METRICS)


def test_port_in_use_is_a_clear_error() -> None:
    a = LiveServer("127.0.0.1", 0)
    try:
        with pytest.raises(InputError, match=rf"--live 127.0.0.1:{a.port}: cannot serve"):
            LiveServer("127.0.0.1", a.port)
    finally:
        a.stop()


# --- in process: LogWriter mirrored to a server -----------------------------------------------


def test_viewer_gets_the_logs_own_bytes_and_a_late_viewer_the_static_topics(
    tmp_path: Path,
) -> None:
    server = LiveServer("127.0.0.1", 0)
    geo = GridGeometry((0.0, 0.0), 2.0, (20, 10))
    out = tmp_path / "live.mcap"
    streets = street_codes(np.eye(20, 10, dtype=bool), np.eye(20, 10, 1, dtype=bool))
    log = log_writer(
        None, out, run=T.RunInfo(), city=T.CityInfo(bases_m=((5.0, 5.0),)),
        streets=(streets, geo), mirror=server,
    )  # fmt: skip
    early = Client(server.url)
    try:
        with log:
            log.write_state(_state(0.0))
            log.write_maps(0.0, {("traffic", "L1"): np.linspace(0, 1, 200).reshape(20, 10)}, geo)
            log.write_metrics(T.MetricsWindow(30.0, 0, 0.0, 30.0, {"eta_cars": 0.5}))
            early.pump(lambda got: {T.SCENE, T.METRICS} <= set(early.channels), 10)
            early.subscribe([T.SCENE, T.METRICS])
            # the run goes on (an epoch at a time) until the subscription has taken effect
            got: list[tuple[str, int, bytes]] = []
            for k in range(1, 400):
                log.write_state(_state(0.5 * k))
                log.write_metrics(
                    T.MetricsWindow(30.0 * k, k, 30.0 * (k - 1), 30.0 * k, {"eta_cars": 1 / k})
                )
                got += early.pump(lambda g: bool(g), 0.05)
                if {T.SCENE, T.METRICS} <= {t for t, _, _ in got}:
                    break
            got += early.pump(lambda g: False, 0.2)
            # a viewer connecting late subscribes to a grid and its scale: it gets the last ones
            late = Client(server.url)
            grid_topic = T.topic_map("traffic", "L1")
            late.pump(lambda g: grid_topic in late.channels, 10)
            late.subscribe([grid_topic, T.GRID_SCALE, T.CITY_STREETS])
            # ... at once: the run writes nothing while the viewer waits for them
            wanted = {grid_topic, T.GRID_SCALE, T.CITY_STREETS}
            late_got = late.pump(lambda g: wanted <= {t for t, _, _ in g}, 10)
            log.write_state(_state(3.0))
            early.close()  # a viewer leaving does not disturb the run
            log.write_state(_state(3.5))
            late.close()
    finally:
        server.stop()
    logged = _log_messages(out)
    scenes = [(t, p) for topic, t, p in got if topic == T.SCENE]
    assert scenes and all(sp in logged[T.SCENE] for sp in scenes)  # the very same bytes
    sc = early.decode(T.SCENE, scenes[-1][1])
    assert {e.id for e in sc.entities} >= {"drone/0", "drone/1", "drone/2", "base/0"}
    metrics = [early.decode(T.METRICS, p) for topic, _, p in got if topic == T.METRICS]
    assert metrics and all(m["values"]["eta_cars"] == 1 / m["window"] for m in metrics)
    late_topics = {t for t, _, _ in late_got}
    assert {grid_topic, T.GRID_SCALE, T.CITY_STREETS} <= late_topics
    grid = late.decode(grid_topic, next(p for t, _, p in late_got if t == grid_topic))
    assert (grid.column_count, grid.row_stride // grid.cell_stride) == (20, 20)
    st = late.decode(T.CITY_STREETS, next(p for t, _, p in late_got if t == T.CITY_STREETS))
    assert st.column_count == 20 and len(st.data) == streets.size  # uint8, one per cell
    scales = [late.decode(T.GRID_SCALE, p) for t, _, p in late_got if t == T.GRID_SCALE]
    assert {sc["topic"] for sc in scales} == {grid_topic, T.CITY_STREETS}
    # every channel the viewers saw is a log channel, with the log's schema name
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    log_schema = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    for topic, ch in early.channels.items():
        assert log_schema[topic] == ch["schemaName"]
    assert logged[T.RUN_END]  # the log was finished properly


# --- end to end: swarmcity run --live with real SUMO ------------------------------------------


@pytest.mark.sumo
def test_run_live_serves_scene_and_metrics_to_a_websocket_client(tmp_path: Path) -> None:
    out = tmp_path / "live.mcap"
    cmd = [
        sys.executable, "-m", "bridge.cli", "run", "--duration", "240", "--drones", "4",
        "--out", str(out), "--no-progress", "--live", "127.0.0.1:0", "--realtime", "15",
        "--set", "traffic.cars=60", "--set", "pedestrians.enabled=false",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        url = None
        assert proc.stdout is not None
        for line in proc.stdout:
            m = re.search(r"serving the run on (ws://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url, proc.stderr.read() if proc.stderr else "no live line"
        c = Client(url)
        # advertised once the city is built and the log opens: minutes on a cold cache
        c.pump(lambda g: {T.SCENE, T.METRICS} <= set(c.channels), 600)
        assert {T.SCENE, T.METRICS} <= set(c.channels), sorted(c.channels)
        c.subscribe([T.SCENE, T.METRICS])
        got = c.pump(lambda g: sum(t == T.METRICS for t, _, _ in g) >= 1, 60)
        c.close()  # disconnect before the end: the run goes on
        rest, err = proc.communicate(timeout=300)
    except (ConnectionClosed, AssertionError):
        proc.kill()
        raise
    assert proc.returncode == 0, err
    scenes = [c.decode(t, p) for t, _, p in got if t == T.SCENE]
    metrics = [c.decode(t, p) for t, _, p in got if t == T.METRICS]
    assert scenes and metrics
    assert sum(e.id.startswith("drone/") for e in scenes[-1].entities) == 4
    assert metrics[0]["t_end_s"] == pytest.approx(30.0 * (metrics[0]["window"] + 1))
    logged = _log_messages(out)
    assert next(p for t, _, p in got if t == T.METRICS) in [d for _, d in logged[T.METRICS]]
    end = json.loads(logged[T.RUN_END][-1][1])
    assert end["status"] == "completed" and end["t_s"] == pytest.approx(240.0, abs=1.0)
    assert "done: 240 simulated s" in rest


@pytest.mark.sumo
def test_run_on_a_port_in_use_stops_before_the_log_is_written(tmp_path: Path) -> None:
    busy = LiveServer("127.0.0.1", 0)
    try:
        out = tmp_path / "never.mcap"
        proc = subprocess.run(
            [sys.executable, "-m", "bridge.cli", "run", "--duration", "10", "--drones", "1",
             "--out", str(out), "--no-progress", "--live", f"127.0.0.1:{busy.port}"],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        busy.stop()
    assert proc.returncode == 2
    assert f"--live 127.0.0.1:{busy.port}: cannot serve" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


# --- the layout shipped for Foxglove ----------------------------------------------------------


def _panels(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def test_layout_has_the_panels_on_the_logs_topics() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    shown = _panels(layout["layout"])
    assert sorted(shown) == sorted(layout["configById"])  # every configured panel is placed
    kinds = sorted(p.split("!")[0] for p in shown)
    assert kinds == ["3D", "Map", "Plot", "Plot", "RawMessages"]
    cfg = layout["configById"]
    three_d = cfg["3D!swarm"]
    assert three_d["topics"][T.SCENE]["visible"] and three_d["topics"][T.CITY_STREETS]["visible"]
    assert three_d["topics"][T.topic_map("traffic", "L2")]["visible"]
    assert three_d["layers"]["grid"]["layerId"] == "foxglove.Grid"
    geo = {T.GEO_BASES, T.GEO_FOOTPRINTS, T.GEO_TRAFFIC}
    assert set(cfg["Map!city"]["topicColors"]) == geo
    assert cfg["Map!city"]["followTopic"].startswith(T.GEO_DRONE_PREFIX)
    assert cfg["RawMessages!events"]["topicPath"] == T.EVENTS
    # plot paths name fields of the logged schemas
    paths = [p["value"] for k in ("Plot!efficiency", "Plot!charges") for p in cfg[k]["paths"]]
    described = set(
        re.findall(r"\w+", T.MetricsWindow.SCHEMA["properties"]["values"]["description"])
    )
    for path in paths:
        topic, _, field = path.partition(".")
        if topic == T.METRICS:
            key = field.removeprefix("values.")
            assert key in described
        else:
            assert topic == T.STATE and field.split("[")[0] in T.SwarmState.SCHEMA["properties"]
    assert any(p.endswith(".E") for p in paths) and any(".charge[" in p for p in paths)


def test_bad_live_options_are_exit_2_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bridge.cli import main

    out = tmp_path / "never.mcap"
    for args, expected in (
        (["--realtime", "0"], "--realtime: must be > 0"),
        (["--live", "localhost:http"], "--live: expected [HOST:]PORT"),
    ):
        assert main(["run", "--out", str(out), *args]) == 2
        captured = capsys.readouterr()
        assert expected in captured.err and "Traceback" not in captured.err
        assert captured.out == ""  # stopped before the run was even announced
    assert not out.exists()
