"""The MCAP log: every topic round-trips, validates, survives truncation and signals."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from bridge.log import topics as T
from bridge.log.reader import LogReader
from bridge.log.settings import LogSettings
from bridge.log.writer import LogWriter
from bridge.traffic.protocol import TrafficFrame
from swarmcity.config import from_mapping
from swarmcity.errors import ConfigError, InputError, LogFormatError
from swarmcity.grid import GridGeometry

GEO = GridGeometry((0.0, 0.0), 2.0, (40, 30))
N = 5
REPO = Path(__file__).resolve().parents[2]


def _state(rng: np.random.Generator, t_s: float) -> T.SwarmState:
    est = rng.random((N, 2)) * 800
    est[0] = np.nan  # a drone without an estimate
    return T.SwarmState(
        t_s,
        np.arange(N),
        rng.random((N, 2)) * 800,
        est,
        rng.normal(size=(N, 2)),
        np.arange(N) % 6,
        rng.random(N),
        rng.integers(-1, 50, (N, 2)),
        ("traffic", "traffic", "pedestrians", "environment", "traffic"),
        rng.random(N) > 0.3,
    )


def _frame(rng: np.random.Generator, t_s: float, nv: int = 7, np_: int = 4) -> TrafficFrame:
    return T.quantise_frame(
        TrafficFrame(
            t_s,
            tuple(f"veh{i}" for i in range(nv)),
            rng.random((nv, 2)) * 800,
            tuple(rng.choice(["passenger", "bus", "truck"], nv).tolist()),
            rng.integers(0, 256, (nv, 3)).astype(np.uint8),
            rng.random(nv) * 5,
            tuple(f"ped{i}" for i in range(np_)),
            rng.random((np_, 2)) * 800,
            int(rng.integers(0, 2)),
        )
    )


def _detections(rng: np.random.Generator, t_s: float) -> T.Detections:
    k = int(rng.integers(0, 4))
    if k == 0:
        return T.Detections.empty(t_s)
    return T.Detections(
        t_s,
        rng.integers(0, N, k),
        tuple(rng.choice(T.DETECTION_KINDS, k).tolist()),
        tuple(f"o{i}" for i in range(k)),
        tuple("passenger" for _ in range(k)),
        rng.integers(0, 256, (k, 3)).astype(np.uint8),
        rng.random((k, 2)) * 800,
        rng.random((k, 2)) * 800,
    )


def _samples(rng: np.random.Generator, t_s: float) -> T.EnvironmentSamples:
    return T.EnvironmentSamples(
        t_s,
        np.arange(N),
        rng.random((N, 2)),
        rng.random(N) * 30,
        rng.random(N) * 100,
        rng.random(N) * 50,
    )


def _decision(rng: np.random.Generator, t_s: float) -> T.Decision:
    c = 4
    return T.Decision(
        t_s,
        2,
        "traffic",
        (3, 4) if t_s > 0 else None,
        (5, 6),
        rng.integers(0, 50, (c, 2)),
        rng.random((6, c)),
        rng.random(6),
        rng.random(c),
        1,
        False,
    )


def write_synthetic(path: Path, n_epochs: int = 40, settings: LogSettings | None = None) -> dict:
    """A log with every topic; returns what was written, by topic."""
    rng = np.random.default_rng(1)
    settings = settings or LogSettings(
        maps_period_s=5.0, truth_env_period_s=10.0, chunk_size_bytes=8192
    )
    run = T.RunInfo(
        seed=7,
        strategy="bbsva",
        task="traffic",
        duration_s=20.0,
        scenario={"swarm": {"n": N}},
        software={"sumo": "1.28.0"},
    )
    city = T.CityInfo("grid", (0.0, 0.0, 80.0, 60.0), ((10.0, 10.0), (70.0, 50.0)), GEO, 16.0)
    rasters = {"road": rng.random(GEO.shape) > 0.5, "district": rng.integers(0, 4, GEO.shape)}
    atts = [T.city_rasters_npz(rasters, GEO), T.scenario_toml("[swarm]\nn = 5\n")]
    out: dict[str, list[Any]] = {}
    with LogWriter(path, settings, run, city, atts) as log:
        for k in range(n_epochs):
            t = k * 0.5
            recs = {
                T.STATE: _state(rng, t),
                T.TRUTH_TRAFFIC: _frame(rng, t),
                T.DETECTIONS: _detections(rng, t),
                T.ENV_SAMPLES: _samples(rng, t),
            }
            log.write_state(recs[T.STATE])
            log.write_traffic(recs[T.TRUTH_TRAFFIC])
            log.write_detections(recs[T.DETECTIONS])
            log.write_env_samples(recs[T.ENV_SAMPLES])
            for topic, r in recs.items():
                out.setdefault(topic, []).append(r)
            if log.due("maps", t):
                layers = {
                    ("traffic", "L1"): rng.random(GEO.shape),
                    ("traffic", "L2"): rng.random(GEO.shape) * 1e-3,
                }
                log.write_maps(t, layers, GEO)
                out.setdefault("maps", []).append((t, layers))
            if log.due("truth_env", t):
                fields = {f: rng.random(GEO.shape) * 20 for f in T.ENV_FIELDS}
                log.write_truth_env(t, fields, GEO)
                out.setdefault("truth_env", []).append((t, fields))
            if k % 10 == 9:
                m = T.MetricsWindow(t, k // 10, t - 5, t, {"eta_cars": 0.3, "E": None})
                log.write_metrics(m)
                out.setdefault(T.METRICS, []).append(m)
            if k % 7 == 3:
                e = T.Event(t, "mode_change", 1, {"from": 0, "to": 1})
                d = _decision(rng, t)
                log.write_event(e)
                log.write_decision(d)
                out.setdefault(T.EVENTS, []).append(e)
                out.setdefault(T.DECISIONS, []).append(d)
        s2 = rng.random(GEO.shape).astype(np.float32)
        log.write_final_map(t, "traffic", "S2", s2, GEO)
        out["final"] = s2
    return out


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    return path, write_synthetic(path)


def test_round_trip_every_topic(synthetic: tuple[Path, dict]) -> None:
    path, out = synthetic
    with LogReader(path) as log:
        assert not log.truncated
        for topic in (
            T.STATE,
            T.TRUTH_TRAFFIC,
            T.DETECTIONS,
            T.ENV_SAMPLES,
            T.METRICS,
            T.DECISIONS,
        ):
            got = list(log.read(topic))
            assert len(got) == len(out[topic]), topic
            for a, b in zip(got, out[topic], strict=True):
                assert T.array_equal_records(a, b), topic
        events = [e for e in log.read(T.EVENTS) if e.kind == "mode_change"]
        assert events == out[T.EVENTS]
        kinds = [e.kind for e in log.read(T.EVENTS)]
        assert kinds[0] == "run_start" and kinds[-1] == "run_end"
        # grids: quantised within scale/2, geometry kept
        maps = list(log.read(T.topic_map("traffic", "L2")))
        assert len(maps) == len(out["maps"])
        for snap, (t, layers) in zip(maps, out["maps"], strict=True):
            ref = layers[("traffic", "L2")]
            assert snap.t_s == t and snap.geometry == GEO
            step = (ref.max() - ref.min()) / 254
            assert np.abs(snap.values - ref).max() <= step / 2 + 1e-15
        env = list(log.read(T.topic_truth_env("humidity")))
        assert len(env) == len(out["truth_env"]) and env[0].geometry.cell_m == 8.0
        coarse = T.coarsen(out["truth_env"][0][1]["humidity"], 4)
        assert np.allclose(env[0].values, coarse, atol=20 / 65534)
        (final,) = log.read(T.topic_final_map("traffic", "S2"))
        assert final.values.dtype == np.float32 and np.array_equal(final.values, out["final"])
        # metadata, attachments, counts
        assert log.run.seed == 7 and log.run.software["sumo"] == "1.28.0"
        assert log.run.scenario == {"swarm": {"n": N}}
        assert log.city.bases_m == ((10.0, 10.0), (70.0, 50.0)) and log.city.grid == GEO
        assert log.settings.maps_period_s == 5.0
        rasters, geo = log.city_rasters()
        assert geo == GEO and rasters["road"].dtype == bool
        assert log.attachment("scenario.toml").startswith(b"[swarm]")
        counts = log.topics()
        assert counts[T.STATE] == 40 and counts[T.SCENE] == 40 and counts[T.RUN_END] == 1
        assert log.run_end is not None and log.run_end.status == "completed"
        assert log.run_end.t_s == 19.5


def test_time_order_and_window(synthetic: tuple[Path, dict]) -> None:
    path, _ = synthetic
    with LogReader(path) as log:
        times = [m.log_time_ns for m in log.messages()]
        assert times == sorted(times)
        sub = [s.t_s for s in log.read(T.STATE, start_s=2.0, end_s=4.0)]
        assert sub == [2.0, 2.5, 3.0, 3.5, 4.0]


def test_messages_validate_against_schemas(synthetic: tuple[Path, dict]) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path, _ = synthetic
    n_json = n_proto = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        validators = {}
        for schema, channel, message in reader.iter_messages():
            assert message.log_time == message.publish_time
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                if schema.id not in validators:
                    sch = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(sch)
                    validators[schema.id] = jsonschema.Draft202012Validator(sch)
                validators[schema.id].validate(json.loads(message.data))
                n_json += 1
            else:
                assert channel.message_encoding == "protobuf"
                assert schema.encoding == "protobuf"
                if schema.name == "foxglove.SceneUpdate":
                    up = SceneUpdate.FromString(message.data)
                    ids = {e.id for e in up.entities}
                    assert {f"drone/{i}" for i in range(N)} | {"base/0", "base/1"} == ids
                    assert all(e.frame_id == "map" for e in up.entities)
                else:
                    assert schema.name == "foxglove.Grid"
                    g = Grid.FromString(message.data)
                    assert g.frame_id == "map" and len(g.data) % g.row_stride == 0
                n_proto += 1
    assert n_json > 100 and n_proto > 40


def test_truncated_log_reads_prefix_with_warning(synthetic: tuple[Path, dict], tmp_path: Path):
    path, out = synthetic
    data = path.read_bytes()
    n_full = len(out[T.STATE])
    seen = []
    for frac in (0.3, 0.55, 0.8, 0.97):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        with pytest.warns(UserWarning, match=r"truncated.*recovered \d+ messages.*t = "):
            log = LogReader(cut)
        with log:
            assert log.truncated and log.run.seed == 7
            states = list(log.read(T.STATE))
            assert len(states) < n_full if frac < 0.8 else len(states) <= n_full
            for a, b in zip(states, out[T.STATE], strict=False):
                assert a == b
            frames = list(log.traffic_frames())
            for a, b in zip(frames, out[T.TRUTH_TRAFFIC], strict=False):
                assert T.frames_equal(a, b)
            assert log.topics()[T.STATE] == len(states)
            # one pass over every topic: decoding a Grid reads /maps/meta in a nested pass,
            # which must not end the outer one
            every = list(log.messages())
            assert len(every) == sum(log.topics().values())
            assert every[-1].log_time_ns == max(m.log_time_ns for m in every)
            if frac < 0.8:
                assert log.run_end is None
            seen.append(len(states))
    assert seen == sorted(seen) and seen[-1] > 0


def test_not_mcap_and_incompatible(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, this is not a log")
    with pytest.raises(LogFormatError, match=r"notes\.mcap.*not an MCAP file"):
        LogReader(bad)
    with pytest.raises(InputError, match="not found"):
        LogReader(tmp_path / "missing.mcap")
    newer = tmp_path / "newer.mcap"
    with LogWriter(newer, run=T.RunInfo(format_version="2.0")):
        pass
    with pytest.raises(LogFormatError, match=r"newer\.mcap.*format version 2\.0"):
        LogReader(newer)


def test_rates_and_error_status(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    path = tmp_path / "err.mcap"
    settings = LogSettings(scene_period_s=1.0, state_period_s=0.0, truth_traffic_period_s=1.5)
    with pytest.raises(ZeroDivisionError), LogWriter(path, settings) as log:
        for k in range(12):
            log.write_state(_state(rng, k * 0.5))
            log.write_traffic(_frame(rng, k * 0.5))
        _ = 1 / 0
    with LogReader(path) as log:
        assert [s.t_s for s in log.read(T.STATE)] == [k * 0.5 for k in range(12)]
        assert [m.log_time_ns / 1e9 for m in log.messages(T.SCENE)] == [0, 1, 2, 3, 4, 5]
        assert [f.t_s for f in log.traffic_frames()] == [0.0, 1.5, 3.0, 4.5]
        end = log.run_end
        assert end is not None and end.status == "error" and "ZeroDivisionError" in end.message
        assert end.t_s == 5.5


def test_settings_from_mapping() -> None:
    s = from_mapping(LogSettings, {"maps_period_s": 30, "compression": "lz4"})
    assert s.maps_period_s == 30.0 and s.compression == "lz4"
    with pytest.raises(ConfigError, match="compression"):
        from_mapping(LogSettings, {"compression": "gzip"})


def test_quantise_frame_matches_stored(synthetic: tuple[Path, dict]) -> None:
    rng = np.random.default_rng(5)
    raw = TrafficFrame(
        0.5,
        ("a",),
        rng.random((1, 2)) * 1000,
        ("bus",),
        np.array([[9, 8, 7]], np.uint8),
        np.array([1.23456]),
        (),
        np.zeros((0, 2)),
    )
    q = T.quantise_frame(raw)
    assert T.frames_equal(T.decode_traffic(T.encode_traffic(raw)), q)
    assert T.frames_equal(T.quantise_frame(q), q)
    assert np.abs(q.vehicle_xy_m - raw.vehicle_xy_m).max() <= 0.005


_SIGNAL_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from bridge.log.writer import LogWriter
    from bridge.log import topics as T
    sig = getattr(signal, sys.argv[2])
    with LogWriter(sys.argv[1]) as log:
        for k in range(100000):
            t = k * 0.5
            log.write_event(T.Event(t, "message", -1, {"k": k}))
            if k == 50:
                os.kill(os.getpid(), sig)
    print("unreachable")
    """
)


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_signal_finishes_log(tmp_path: Path, signame: str) -> None:
    path = tmp_path / f"{signame}.mcap"
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNAL_SCRIPT, str(path), signame],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode != 0 and "unreachable" not in proc.stdout
    assert "KeyboardInterrupt" in proc.stderr or "RunInterrupted" in proc.stderr
    with LogReader(path) as log:  # no warning: the summary is there
        assert not log.truncated
        end = log.run_end
        assert end is not None and end.status == "interrupted" and signame in end.message
        assert end.t_s == 25.0
        assert log.topics()[T.EVENTS] == 51 + 2


def test_scene_builder_matches_scene_update() -> None:
    rng = np.random.default_rng(2)
    b = T.SceneBuilder(((1.0, 2.0),))
    for k in range(4):
        st = _state(rng, k * 0.5)
        st = T.SwarmState(**{**st.__dict__, "mode": rng.integers(0, 6, N)})
        assert b.build(st) == T.scene_update(st, ((1.0, 2.0),))


def test_quantise_by_hand() -> None:
    """Cases worked out by hand: codes = clip(rint((x - min) / scale), 0, levels) with
    scale = (max - min) / levels over the finite values, levels = nan_code - 1."""
    # uint8: nan_code 255, levels 254; [0, 2.54] -> scale 0.01
    codes, scale, offset, nan_code = T.quantise(np.array([[0.0, 1.27], [2.54, np.nan]]), "uint8")
    assert (nan_code, offset) == (255, 0.0)
    assert scale == pytest.approx(0.01, rel=1e-12)
    np.testing.assert_array_equal(codes, [[0, 127], [254, 255]])
    assert codes.dtype == np.uint8
    # uint16: nan_code 65535, levels 65534; [-1, 1] -> scale 2/65534; 0 -> 32767; inf -> nan_code
    codes, scale, offset, nan_code = T.quantise(np.array([-1.0, 0.0, 1.0, np.inf]), "uint16")
    assert (nan_code, offset) == (65535, -1.0)
    assert scale == pytest.approx(2.0 / 65534, rel=1e-12)
    np.testing.assert_array_equal(codes, [0, 32767, 65534, 65535])
    # rounding to the nearest level: [0, 254] with scale 1, 0.4 -> 0, 0.6 -> 1, 253.5 -> 254 (even)
    codes, scale, _, _ = T.quantise(np.array([0.0, 0.4, 0.6, 253.5, 254.0]), "uint8")
    assert scale == 1.0
    np.testing.assert_array_equal(codes, [0, 0, 1, 254, 254])
    # a constant field: scale 1 by convention, every code 0; no finite value: offset 0
    codes, scale, offset, _ = T.quantise(np.full((3, 2), 2.5), "uint8")
    assert (scale, offset) == (1.0, 2.5) and not codes.any()
    codes, scale, offset, nan_code = T.quantise(np.array([np.nan, -np.inf]), "uint8")
    assert (scale, offset) == (1.0, 0.0)
    np.testing.assert_array_equal(codes, [nan_code, nan_code])
    # round trip: error at most scale / 2; layout (C or Fortran order) does not matter
    rng = np.random.default_rng(7)
    a = rng.normal(size=(40, 30))
    for dtype in ("uint8", "uint16"):
        codes, scale, offset, nan_code = T.quantise(a, dtype)
        back = T.dequantise(codes, scale, offset, nan_code)
        assert np.abs(back - a).max() <= scale / 2 * (1 + 1e-9)
        f = T.quantise(np.asfortranarray(a), dtype)
        np.testing.assert_array_equal(f[0], codes)
        assert f[1:] == (scale, offset, nan_code)


def test_a_record_declared_once_gives_its_schema_and_codec() -> None:
    """A new record needs only its column declarations: the JSON Schema and the codec follow."""
    import jsonschema

    from bridge.log.jsonrecord import INT, NUM, NUM_OR_NULL, Record, column, json_record

    @json_record("/my/topic", "me.Sample", "A user's record.")
    class Sample(Record):
        t_s: float = column("time")
        ids: np.ndarray = column("ints", ("id", "object ids"))
        xy_m: np.ndarray = column("xy", ("x", "x, m"), ("y", "y, m"), item=NUM_OR_NULL)
        level: np.ndarray = column("floats", item=NUM)
        label: str = column("str", default="")

    s = Sample.SCHEMA
    assert s["title"] == "me.Sample" and s["required"] == ["id", "label", "level", "t_s", "x", "y"]
    assert s["properties"]["x"] == {"type": "array", "items": NUM_OR_NULL, "description": "x, m"}
    assert s["properties"]["level"]["items"] == NUM  # named after its field
    assert s["properties"]["id"]["items"] == INT and s["properties"]["label"] == {"type": "string"}
    r = Sample(2.5, np.array([7, 9]), np.array([[1.0, 2.0], [3.0, np.nan]]), np.array([0.5, 1]))
    data = r.encode()
    assert json.loads(data) == {
        "t_s": 2.5, "id": [7, 9], "x": [1.0, 3.0], "y": [2.0, None], "level": [0.5, 1.0],
        "label": "",
    }  # fmt: skip
    jsonschema.validate(json.loads(data), s)
    assert Sample.decode(data) == r and Sample.decode(data).ids.dtype == np.int64
    with pytest.raises(ValueError, match="unknown column kind 'floaty'"):
        column("floaty")
