"""A traffic source that replays ``/truth/traffic`` from a recorded log.

Cars never react to drones, so the recorded frames are exactly the traffic a live run would see,
provided the live run sensed :func:`bridge.log.topics.quantise_frame` frames (it must). This module
imports no SUMO.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator

from bridge.log import topics as T
from bridge.log.reader import LogReader
from bridge.traffic.protocol import TrafficFrame
from swarmcity.errors import InputError, SimulationError, SwarmCityError

_TOL_NS = 1_000  # 1 µs


class ReplaySource:
    """:class:`~bridge.traffic.protocol.TrafficSource` reading ``/truth/traffic`` of ``log_path``.

    Args:
        log_path: a SwarmCity MCAP log with ``/truth/traffic``.
        step_s: the step the replay is asked to deliver (default: the log's epoch). Refused with a
            :class:`SwarmCityError` if the log's truth period is longer than ``step_s`` or does not
            divide it.

    ``advance(t_s)`` returns the recorded frame at ``t_s`` (a multiple of ``step_s``, never
    backwards); a time with no recorded frame, or past the end of the log, is a
    :class:`~swarmcity.errors.SimulationError`. Before the run starts, :meth:`check_covers` and
    :meth:`check_city` refuse a log that is too short or was recorded on another network.
    """

    def __init__(self, log_path: str | os.PathLike[str], step_s: float | None = None) -> None:
        self._reader = LogReader(log_path)
        r = self._reader
        epoch_s = r.run.epoch_s
        period_s = r.settings.truth_traffic_period_s
        recorded_s = max(period_s, epoch_s) if period_s > 0 else epoch_s
        self.step_s = float(step_s) if step_s is not None else recorded_s
        if r.topics().get(T.TRUTH_TRAFFIC, 0) == 0:
            self._reader.close()
            raise SwarmCityError(f"{log_path}: the log has no {T.TRUTH_TRAFFIC} frames to replay")
        rec_ns, step_ns = T.log_time_ns(recorded_s), T.log_time_ns(self.step_s)
        off_grid = abs(step_ns - round(step_ns / rec_ns) * rec_ns) > _TOL_NS
        if step_ns < rec_ns - _TOL_NS or off_grid:
            self._reader.close()
            raise SwarmCityError(
                f"{log_path}: {T.TRUTH_TRAFFIC} was recorded every {recorded_s:g} s, but the replay"
                f" is asked for a step of {self.step_s:g} s; replay a step that is a multiple of "
                f"{recorded_s:g} s, or record the truth more often (log.truth_traffic_period_s)"
            )
        self._frames: Iterator[TrafficFrame] | None = self._reader.traffic_frames()
        self._current: TrafficFrame | None = None
        self._t_last_ns = -(2**62)

    def last_frame_s(self) -> float:
        """Time of the last recorded frame, s (reads every frame: for messages)."""
        t_s = -math.inf
        for f in self._reader.traffic_frames():
            t_s = max(t_s, f.t_s)
        return t_s

    def check_covers(self, last_t_s: float, duration_s: float) -> None:
        """:class:`InputError` unless the log has a frame at (or after) ``last_t_s``, the last
        instant a run of ``duration_s`` seconds asks for."""
        frames = self._reader.traffic_frames(start_s=last_t_s - _TOL_NS / 1e9)
        try:
            ok = next(frames, None) is not None
        finally:
            frames.close()  # type: ignore[attr-defined]
        if ok:
            return
        end_s = self.last_frame_s()
        longest_s = max(end_s, 0.0) + self.step_s
        cut = " (the log is truncated)" if self._reader.truncated else ""
        raise InputError(
            f"{self._reader.path}: records traffic up to t = {end_s:g} s only{cut}, but "
            f"run.duration_s = {duration_s:g} s needs frames up to t = {last_t_s:g} s; replay "
            f"a log at least as long as the run, or set --duration {longest_s:g} or less"
        )

    def check_city(self, city: T.CityInfo) -> None:
        """:class:`InputError` if the log was recorded on another network or city box than
        ``city`` (the run's): compares the network digest (when both logs record one) and the
        box. A log that records neither (an old or a hand-made one) passes."""
        rec = self._reader.city
        problems = []
        if rec.net_digest and city.net_digest and rec.net_digest != city.net_digest:
            problems.append(f"network digest {rec.net_digest}, this run's {city.net_digest}")
        known = any(v != 0.0 for v in rec.bbox_m)
        if known and not all(
            abs(a - b) <= 1e-3 for a, b in zip(rec.bbox_m, city.bbox_m, strict=True)
        ):
            problems.append(f"city box {_box(rec.bbox_m)} m, this run's {_box(city.bbox_m)} m")
        if problems:
            raise InputError(
                f"{self._reader.path}: recorded on another network than this run's city: "
                f"{'; '.join(problems)}; replay it with the city it was recorded on (the same "
                "[city] settings or --net)"
            )

    def advance(self, t_s: float) -> TrafficFrame:
        """The recorded frame at ``t_s``."""
        if self._frames is None:
            raise SimulationError("replay source is closed")
        t_ns = T.log_time_ns(t_s)
        if t_ns < self._t_last_ns - _TOL_NS:
            raise SimulationError(
                f"replay cannot go backwards (from t = {self._t_last_ns / 1e9} s to {t_s} s)"
            )
        self._t_last_ns = t_ns
        cur = self._current
        while cur is None or T.log_time_ns(cur.t_s) < t_ns - _TOL_NS:
            cur = next(self._frames, None)
            if cur is None:
                raise SimulationError(
                    f"{self._reader.path}: the recorded traffic ends before t = {t_s} s"
                )
        self._current = cur
        if abs(T.log_time_ns(cur.t_s) - t_ns) > _TOL_NS:
            raise SimulationError(
                f"{self._reader.path}: no recorded traffic frame at t = {t_s} s (next at "
                f"{cur.t_s} s)"
            )
        return cur

    def close(self) -> None:
        """Close the log. Idempotent."""
        if self._frames is not None:
            self._frames = None
            self._reader.close()

    def __enter__(self) -> ReplaySource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _box(b: tuple[float, float, float, float]) -> str:
    """``x0-x1 x y0-y1`` of (x_min, y_min, x_max, y_max)."""
    return f"{b[0]:g}-{b[2]:g} x {b[1]:g}-{b[3]:g}"
