"""A traffic source that replays ``/truth/traffic`` from a recorded log.

Cars never react to drones, so the recorded frames are exactly the traffic a live run would see,
provided the live run sensed :func:`bridge.log.topics.quantise_frame` frames (it must). This module
imports no SUMO.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

from bridge.log import topics as T
from bridge.log.reader import LogReader
from bridge.traffic.protocol import TrafficFrame
from swarmcity.errors import SimulationError, SwarmCityError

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
    :class:`~swarmcity.errors.SimulationError`.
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
