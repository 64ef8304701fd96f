"""The co-simulation clock: simulated time is an integer tick times a fixed control step.

Three periods, all whole multiples of one another and validated at load time:

- the control tick ``control_dt_s`` (default 0.1 s): drone dynamics, control and batteries;
- the epoch ``epoch_s`` (default 0.5 s, the 2 Hz broadcast rate): sensing, radio, maps, metrics;
- the SUMO step ``sumo_step_s`` (default 0.5 s): must divide the epoch, since objects are needed
  at every sensing instant.

Time is never taken from the wall clock. ``log_time_ns`` is ``tick * control_dt_ns``, exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarmcity.errors import ConfigError

NS_PER_S = 1_000_000_000

#: The scenario field each period comes from (named in error messages).
FIELDS = {
    "control_dt_s": "swarm.motion.control_dt_s",
    "epoch_s": "swarm.radio.period_s",
    "sumo_step_s": "traffic.step_s",
    "duration_s": "run.duration_s",
}


def _ratio(a_s: float, b_s: float) -> int | None:
    """``a / b`` if it is a whole number >= 1 (within 1e-9), else None."""
    r = a_s / b_s
    n = round(r)
    return n if n >= 1 and abs(r - n) < 1e-9 else None


@dataclass(frozen=True)
class Clock:
    """Tick arithmetic for one run.

    Attributes:
        control_dt_s: control tick, seconds.
        epoch_s: broadcast / sensing epoch, seconds.
        sumo_step_s: SUMO's step length, seconds.
        duration_s: mission length, seconds.
    """

    control_dt_s: float
    epoch_s: float
    sumo_step_s: float
    duration_s: float

    def __post_init__(self) -> None:
        for name in ("control_dt_s", "epoch_s", "sumo_step_s", "duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError("", FIELDS[name], f"expected a finite number > 0, got {value!r}")
        if _ratio(self.epoch_s, self.control_dt_s) is None:
            raise ConfigError(
                "",
                FIELDS["epoch_s"],
                f"the epoch ({self.epoch_s:g} s) must be a whole multiple of the control tick "
                f"{FIELDS['control_dt_s']} ({self.control_dt_s:g} s)",
            )
        if _ratio(self.epoch_s, self.sumo_step_s) is None:
            raise ConfigError(
                "",
                FIELDS["sumo_step_s"],
                f"SUMO's step must divide the epoch {FIELDS['epoch_s']} = {self.epoch_s:g} s "
                "a whole number of times (objects are needed at every sensing instant), "
                f"got {self.sumo_step_s:g} s",
            )
        if self.duration_s < self.epoch_s - 1e-9:
            raise ConfigError(
                "",
                FIELDS["duration_s"],
                f"the mission must last at least one epoch ({self.epoch_s:g} s), "
                f"got {self.duration_s:g}",
            )

    @property
    def ticks_per_epoch(self) -> int:
        """Control ticks per epoch (5 at the defaults)."""
        r = _ratio(self.epoch_s, self.control_dt_s)
        assert r is not None
        return r

    @property
    def n_epochs(self) -> int:
        """Number of epochs in the mission: epochs at t = 0, T_b, ..., < duration."""
        return int(self.duration_s / self.epoch_s + 1e-9)

    @property
    def control_dt_ns(self) -> int:
        return round(self.control_dt_s * NS_PER_S)

    def epoch_time_s(self, k: int) -> float:
        """Simulated time of epoch ``k``, seconds (computed from integers, so exact in ns)."""
        return self.epoch_time_ns(k) / NS_PER_S

    def epoch_time_ns(self, k: int) -> int:
        """Simulated time of epoch ``k`` in integer nanoseconds (the MCAP ``log_time``)."""
        return k * self.ticks_per_epoch * self.control_dt_ns
