"""Root parameter tree of the swarm (spec algorithm.md §3-§6, §12-§13).

Every section is a frozen dataclass declared with :func:`swarmcity.config.param`; defaults are the
spec's start values (§12 table), ranges are the spec's validity/tuning ranges. Build from a TOML
mapping with ``from_mapping(SwarmParams, data["swarm"])``.

The body engineer's sections are composed here under their own keys: ``radio``, ``faults``
(radio.py), ``vehicle`` (models.py, §7.3), ``control`` (control.py, §7.1-§7.2), ``battery``
(battery.py, §9), ``avoidance`` (avoidance.py, §8). Motion keeps only the nominal speed and the
control tick; the carrot gain and the speed cap live in ``control``, τ_pm in ``vehicle``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from swarmcity.avoidance import AvoidanceParams
from swarmcity.battery import BatteryParams
from swarmcity.config import Config, param
from swarmcity.control import ControlParams
from swarmcity.errors import ConfigError
from swarmcity.models import VehicleParams
from swarmcity.radio import FaultParams, RadioParams

__all__ = [
    "BaselineParams",
    "BehaviourParams",
    "EnvironmentLayerParams",
    "KnowledgeParams",
    "LayerParams",
    "MotionParams",
    "RoadTaskParams",
    "SensingParams",
    "SwarmParams",
]


@dataclass(frozen=True)
class EnvironmentLayerParams(Config):
    """Layer P of the environment task (spec §4.1; excerpt §10.1.2: plain BB-SvA)."""

    d_p_m2_s: float = param(0.5, lo=0.0, hi=5.0, doc="diffusion D_P, m^2/s (tuning [0.01, 5])")
    rho_p_1_s: float = param(0.0, lo=0.0, hi=1e-2, doc="evaporation rho_P, 1/s")
    delta_p: float = param(1.0, lo=0.0, hi=1.0, doc="consumption on entry delta_P (tuning [0.3,1])")


@dataclass(frozen=True)
class RoadTaskParams(Config):
    """Layers L1/L2 of the traffic or pedestrian task (spec §4.2-§4.3; excerpt §10.1.2)."""

    s_off_ratio: float = param(0.05, lo=0.0, hi=0.5, doc="S_off/S_road (S_road = 1 1/s)")
    d_road_m2_s: float = param(1.0, lo=0.0, hi=5.0, doc="L1 diffusion on the mask D_road, m^2/s")
    d_off_m2_s: float = param(0.05, lo=0.0, hi=0.5, doc="L1 diffusion off the mask D_off, m^2/s")
    delta_l1: float = param(1.0, lo=0.0, hi=1.0, doc="L1 consumption on entry")
    d2_m2_s: float = param(1.0, lo=0.0, hi=5.0, doc="L2 diffusion on the mask D2, m^2/s")
    rho_l2_1_s: float = param(1.0 / 120.0, lo=0.0, hi=1.0 / 20.0, doc="L2 evaporation, 1/s")
    delta_l2: float = param(1.0, lo=0.0, hi=1.0, doc="L2 consumption on entry")
    kappa: float = param(0.5, lo=0.0, hi=1.0, doc="weight of L2 in b1")
    dt_cars_s: float = param(10.0, lo=0.0, hi=60.0, doc="suppression time Delta t_cars, s")
    r_cars_m: float = param(5.0, lo=0.0, hi=20.0, doc="suppression radius R_cars, m")
    lambda_s_1_s: float = param(0.0, lo=0.0, doc="S2 forgetting rate lambda_S, 1/s (0: permanent)")


@dataclass(frozen=True)
class LayerParams(Config):
    """All task layers (spec §4, §5.3)."""

    environment: EnvironmentLayerParams = param(factory=EnvironmentLayerParams)
    traffic: RoadTaskParams = param(factory=RoadTaskParams)
    pedestrians: RoadTaskParams = param(factory=RoadTaskParams)
    consumption: str = param("entry", choices=("entry", "continuous"), doc="spec §5.3 step 2")
    k_delta_1_s: float = param(1.0, lo=0.0, doc="continuous consumption rate k_delta, 1/s")
    max_step_epochs: int = param(
        4,
        lo=1,
        hi=64,
        doc="largest FTCS step in epochs: each layer steps at the largest multiple of T_b within"
        " c_s = 0.9 x its stability limit dl^2/(4 D_max + rho dl^2) (the source's largest stable"
        " step), at most this many; 1 = every epoch (spec §5.2)",
    )


@dataclass(frozen=True)
class BehaviourParams(Config):
    """Behaviours B1-B6 and the decision epoch (spec §3, §12 start values)."""

    weights: tuple[float, float, float, float, float, float] = param(
        (0.45, 0.20, 0.15, 0.10, 0.05, 0.05), lo=0.0, hi=1e6, doc="w1..w6, normalised to sum 1"
    )
    d_r_m: float = param(32.0, lo=1e-6, hi=96.0, doc="B2 keep-distance radius d_R, m")
    n_s: int = param(1, choices=(1, 2, 4), doc="B3 straightness exponent")
    d_b_m: float = param(16.0, lo=1e-6, hi=48.0, doc="B4 border distance d_B, m")
    r_ff_m: float = param(128.0, lo=0.0, hi=320.0, doc="B5 far-field radius R_ff, m")
    r_dec_m: float = param(4.8, lo=0.0, hi=9.6, doc="decision radius r_dec, m (0.3 l_s)")

    def validate(self) -> None:
        """Weights must not all be zero."""
        if sum(self.weights) <= 0:
            raise ConfigError("", "weights", "at least one weight must be > 0")


@dataclass(frozen=True)
class BaselineParams(Config):
    """Baseline goal selectors (spec §13)."""

    rho_e_1_s: float = param(0.01, lo=1e-3, hi=0.1, doc="EVAP marker decay rho_E, 1/s")


@dataclass(frozen=True)
class SensingParams(Config):
    """Footprint and initial-age guess (spec §1; metrics.md §1)."""

    footprint_radius_m: float = param(
        10.0,
        lo=0.0,
        lo_open=True,
        hi=100.0,
        doc="R_f, m (a camera footprint: 10 m at 20 m altitude; at most 100 m)",
    )
    e0: float = param(0.6, lo=0.0, lo_open=True, hi=1.0, doc="initial efficiency guess E0")


@dataclass(frozen=True)
class MotionParams(Config):
    """Clocks and nominal motion (spec §0, §1 V_n); tracking gains are in ``control``."""

    speed_m_s: float = param(
        5.0, lo=0.0, lo_open=True, hi=30.0, doc="nominal speed V_n, m/s (a multirotor: <= 30)"
    )
    control_dt_s: float = param(0.1, lo=1e-3, hi=1.0, doc="control tick dt_c, s")


@dataclass(frozen=True)
class KnowledgeParams(Config):
    """Knowledge and map sharing (spec §6.2, §6.5)."""

    map_mode: Literal["auto", "shared", "per_agent"] = param(
        "auto", doc="auto = shared only when no message can be lost (bit-identical, §6.5)"
    )
    t_stale_s: float = param(5.0, lo=0.0, doc="neighbour entries older than this are dropped, s")
    extrapolate_max_s: float = param(2.0, lo=0.0, doc="max extrapolation of neighbours, s")
    # Design choice (spec §5.4): the maps start from the true initial ages a(0), phi(0) = S·a(0),
    # the same array the metrics start from; "none" starts them at zero (the swarm knows nothing
    # of the ages at t = 0; the metrics still start from a(0)). The plain-area ablation switches it.
    initial_maps: Literal["truth", "none"] = param(
        "truth", doc="initial maps: truth = phi(0) = S·a(0) (spec §5.4); none = phi(0) = 0"
    )


@dataclass(frozen=True)
class SwarmParams(Config):
    """Root of the swarm configuration (the ``[swarm]`` table of a scenario)."""

    layers: LayerParams = param(factory=LayerParams)
    behaviours: BehaviourParams = param(factory=BehaviourParams)
    baselines: BaselineParams = param(factory=BaselineParams)
    sensing: SensingParams = param(factory=SensingParams)
    motion: MotionParams = param(factory=MotionParams)
    knowledge: KnowledgeParams = param(factory=KnowledgeParams)
    radio: RadioParams = param(factory=RadioParams)
    faults: FaultParams = param(factory=FaultParams)
    vehicle: VehicleParams = param(factory=VehicleParams)
    control: ControlParams = param(factory=ControlParams)
    battery: BatteryParams = param(factory=BatteryParams)
    avoidance: AvoidanceParams = param(factory=AvoidanceParams)

    @property
    def epoch_s(self) -> float:
        """Broadcast/map epoch T_b, s."""
        return self.radio.period_s

    def validate(self) -> None:
        """The epoch must be a whole multiple of the control tick (spec §0, §10)."""
        ratio = self.radio.period_s / self.motion.control_dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                "", "radio.period_s", "must be a whole multiple of motion.control_dt_s"
            )

    def can_lose_messages(self, diagonal_m: float) -> bool:
        """Whether faults can make deliveries differ between receivers (spec §6.5)."""
        f = self.faults
        return f.p_loss > 0.0 or (math.isfinite(f.r_com_m) and f.r_com_m < diagonal_m)
