"""Watch a run live in Foxglove: the log's own channels served over the Foxglove WebSocket protocol.

``swarmcity run --live [HOST:]PORT`` starts a :class:`LiveServer` (foxglove-sdk's own server,
``foxglove.start_server``, protocol ``foxglove.websocket.v1``) *before* the run starts, so a port
in use is a clear error (exit 2) before a byte of the log is written. The
:class:`~bridge.log.writer.LogWriter` is then given the server as its ``mirror``: the server wraps
the writer's MCAP writer in a :class:`_Tee`, which passes every schema, channel and message to the
MCAP file unchanged and logs the very same bytes on a foxglove channel with the same topic, schema
name, schema encoding, schema data and message encoding. The live view therefore has exactly the
log's topics and schemas (there is no second set of definitions), and the log is written as
usual whatever the viewers do.

Costs: with ``--live`` off nothing of this module is imported or called. With ``--live`` on and
no viewer, each message costs one extra Python call and one foxglove ``log`` (which returns at once
when nobody subscribed); ``benchmarks/bench_live.py`` measures it.

Late viewers: the last message of each *static* topic (the streets, bases on the map, the latest
pheromone and truth grids with their ``/maps/meta`` scales, the geo traffic map) is kept; when a
viewer subscribes to one of them it is sent again at once (from the server's subscribe
callback), so the viewer need not wait for the next snapshot.

``--realtime FACTOR`` (:class:`Pacer`) paces the simulation against the wall clock: simulated
time ``t_s`` is reached no earlier than ``t_s / FACTOR`` wall seconds after the start.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bridge.log import topics as T
from swarmcity.errors import ConfigError, InputError

DEFAULT_HOST = "127.0.0.1"
#: The port the Foxglove app connects to by default.
DEFAULT_PORT = 8765

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LiveOptions:
    """How to serve and pace a run.

    Attributes:
        host: interface to bind (``127.0.0.1`` = this machine only; ``0.0.0.0`` = every one).
        port: TCP port (0 = any free port).
        realtime: pacing factor (simulated s per wall s); 0 = as fast as it goes.
        serve: whether to serve at all (``--realtime`` alone paces without serving).
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    realtime: float = 0.0
    serve: bool = True


def parse_endpoint(text: str) -> tuple[str, int]:
    """``"[HOST:]PORT"`` -> (host, port); raises :class:`ConfigError` naming ``--live``."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(
            "--live", "", f"expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765, got {text!r}"
        ) from None
    if not 0 <= port <= 65535:
        raise ConfigError("--live", "", f"port must be in 0..65535, got {port}")
    return host, port


def is_static(topic: str) -> bool:
    """Whether a late viewer should get the last message of ``topic`` at once."""
    return (
        topic in T.LIVE_STATIC_TOPICS
        or topic.startswith(T.MAPS_PREFIX)  # /maps/<task>/<layer>, /maps/meta, /maps/final/...
        or topic.startswith(T.TRUTH_ENV_PREFIX)
    )


class _Listener:
    """foxglove ``ServerListener``: a viewer subscribing to a static channel is sent its last
    message at once (called on the server's thread; foxglove channels are thread-safe)."""

    def __init__(self, server: LiveServer) -> None:
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        topic = str(channel.topic)
        if is_static(topic):
            for t in list(self._server._tees):
                t.replay(topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        pass


class LiveServer:
    """The foxglove WebSocket server of one run (its own foxglove ``Context``).

    Args:
        host, port: where to listen (port 0: any free port, see :attr:`port`).
        name: server name shown by Foxglove.

    Raises:
        InputError: the port is in use or the host cannot be bound (exit 2).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "") -> None:
        import foxglove

        self._foxglove = foxglove
        self.context = foxglove.Context()
        self._tees: list[_Tee] = []
        try:
            self._server = foxglove.start_server(
                name=name or "swarmcity",
                host=host,
                port=port,
                context=self.context,
                server_listener=_Listener(self),
            )
        except RuntimeError as exc:
            raise InputError(
                f"--live {host}:{port}: cannot serve there ({exc}); "
                "choose another port, e.g. --live 8766, or stop what uses it"
            ) from None
        self.host = host
        self.port: int = int(self._server.port)

    @property
    def url(self) -> str:
        """The address to open in Foxglove (Open connection -> Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def tee(self, mcap_writer: Any) -> _Tee:
        """Wrap an ``mcap.writer.Writer``: everything goes to it, messages also to viewers."""
        t = _Tee(mcap_writer, self)
        self._tees.append(t)
        return t

    def stop(self) -> None:
        """Close the channels and stop serving (viewers are disconnected). Idempotent."""
        for t in self._tees:
            t.close_channels()
        self._tees = []
        if self._server is not None:
            self._server.stop()
            self._server = None


class _Tee:
    """An ``mcap.writer.Writer`` proxy that mirrors schemas, channels and messages to a
    :class:`LiveServer`. Every other attribute is the wrapped writer's."""

    def __init__(self, inner: Any, server: LiveServer) -> None:
        self._inner = inner
        self._server = server
        self._schemas: dict[int, Any] = {}
        self._channels: dict[int, Any] = {}
        self._static: dict[int, bool] = {}
        self._topic: dict[int, str] = {}
        self._latched: dict[int, tuple[int, bytes]] = {}  # channel -> last (log_time, data)
        self._latched_meta: dict[int, tuple[int, bytes]] = {}  # grid channel -> its scale
        self._meta_ch = -1
        self._pending_meta: tuple[int, bytes] | None = None
        self._enabled = True

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = int(self._inner.register_schema(name, encoding, data))
        self._schemas[sid] = self._server._foxglove.Schema(
            name=name, encoding=encoding, data=bytes(data)
        )
        return sid

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        ch = int(self._inner.register_channel(topic, message_encoding, schema_id, metadata or {}))
        self._channels[ch] = self._server._foxglove.Channel(
            topic,
            schema=self._schemas.get(schema_id),
            message_encoding=message_encoding,
            context=self._server.context,
        )
        self._static[ch] = is_static(topic)
        self._topic[ch] = topic
        if topic == T.GRID_SCALE:
            self._meta_ch = ch
        return ch

    def add_message(
        self,
        channel_id: int,
        log_time: int,
        data: bytes,
        publish_time: int,
        sequence: int = 0,
    ) -> None:
        self._inner.add_message(channel_id, log_time, data, publish_time, sequence)
        if not self._enabled:
            return
        try:
            self._channels[channel_id].log(data, log_time=log_time)
            if self._static[channel_id]:
                self._latch(channel_id, log_time, data)
        except Exception as exc:  # the live view must never harm the log
            self._enabled = False
            _log.warning("live view stopped (the log goes on): %s", exc)

    def _latch(self, ch: int, log_time: int, data: bytes) -> None:
        """Keep the last message of a static channel; a /maps/meta scale is kept with the grid
        that follows it (the writer writes the scale, then its grid, at the same time)."""
        if ch == self._meta_ch:
            self._pending_meta = (log_time, data)
            return
        meta = self._pending_meta
        if meta is not None and meta[0] == log_time:
            self._latched_meta[ch] = meta
        self._pending_meta = None
        self._latched[ch] = (log_time, data)

    def replay(self, topic: str) -> None:
        """Send the kept messages of ``topic`` again (to the viewer that just subscribed)."""
        if not self._enabled:
            return
        try:
            if topic == T.GRID_SCALE:
                meta = self._channels.get(self._meta_ch)
                for log_time, data in list(self._latched_meta.values()):
                    if meta is not None:
                        meta.log(data, log_time=log_time)
                return
            for ch, name in list(self._topic.items()):
                if name != topic or ch not in self._latched:
                    continue
                scale = self._latched_meta.get(ch)
                if scale is not None and self._meta_ch in self._channels:
                    self._channels[self._meta_ch].log(scale[1], log_time=scale[0])
                log_time, data = self._latched[ch]
                self._channels[ch].log(data, log_time=log_time)
        except Exception as exc:  # pragma: no cover - never harm the run
            _log.warning("live view: could not resend %s: %s", topic, exc)

    def close_channels(self) -> None:
        for c in self._channels.values():
            c.close()
        self._channels = {}
        self._enabled = False


class Pacer:
    """Paces simulated time against the wall clock (``--realtime FACTOR``).

    ``wait(t_s)`` sleeps until ``t_s / factor`` wall seconds have passed since the first call.
    After a stall (the simulation fell more than ``max_lag_s`` wall seconds behind, e.g. while
    numba compiled a kernel) the pace restarts from there: the run never races to catch up, so
    a viewer does not see minutes pass in a blink.
    """

    max_lag_s = 1.0

    def __init__(self, factor: float) -> None:
        if not factor > 0:
            raise ConfigError("--realtime", "", f"must be > 0 (1 = real time), got {factor}")
        self.factor = float(factor)
        self._wall0: float | None = None
        self._t0_s = 0.0

    def wait(self, t_s: float) -> None:
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0_s = now, t_s
            return
        lag = self._wall0 + (t_s - self._t0_s) / self.factor - now
        if lag > 0:
            time.sleep(lag)
        elif lag < -self.max_lag_s:
            self._wall0, self._t0_s = now, t_s


def epoch_callback(
    options: LiveOptions | None, then: Callable[[int, float], None] | None
) -> Callable[[int, float], None] | None:
    """The ``on_epoch(k, t_s)`` of a run: pacing (if ``options.realtime``), then ``then``."""
    if options is None or options.realtime <= 0:
        return then
    pacer = Pacer(options.realtime)

    def on_epoch(k: int, t_s: float) -> None:
        if then is not None:
            then(k, t_s)
        pacer.wait(t_s)

    return on_epoch


def start(options: LiveOptions | None) -> LiveServer | None:
    """Start the server of ``options`` (None when not serving); prints where to connect."""
    if options is None or not options.serve:
        return None
    server = LiveServer(options.host, options.port)
    print(
        f"live: serving the run on {server.url} (Foxglove: Open connection -> "
        "Foxglove WebSocket; layout: docs/foxglove-layout.json)",
        flush=True,
    )
    return server
