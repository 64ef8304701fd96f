"""The genes of ``swarmcity tune`` (spec algorithm.md §12): each tuned swarm parameter as a gene
u in [0, 1] mapped onto its range (``lin``, ``log``, ``int`` choices, or ``zero_or_log`` for rho_P:
0 below 0.2, else log), the table of genes per task, and the mapping of a gene vector to a
scenario's ``--set`` overrides (the six weights normalised to sum 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from swarmcity.config import param
from swarmcity.errors import ConfigError

# --- genes ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Gene:
    """One tuned parameter: gene value u in [0, 1] -> value in [lo, hi] on ``scale``."""

    name: str = param(doc="short name (``--genes``)")
    key: str = param(doc="dotted field under [swarm], ``{layer}`` is the task's layer table")
    lo: float = param(0.0, doc="lower end of the range (unit of the field)")
    hi: float = param(1.0, doc="upper end of the range")
    scale: Literal["lin", "log", "int", "zero_or_log", "weight"] = param("lin", doc="mapping")
    tasks: tuple[str, ...] = param(("all",), doc="swarm tasks this gene applies to")
    choices: tuple[float, ...] = param((), doc="values of an ``int`` gene")

    def value(self, u: float) -> float:
        """The parameter value of gene value ``u`` (clipped to [0, 1])."""
        u = min(1.0, max(0.0, float(u)))
        if self.scale == "int":
            return self.choices[min(len(self.choices) - 1, int(u * len(self.choices)))]
        if self.scale in ("log", "zero_or_log"):
            if self.scale == "zero_or_log":
                if u < 0.2:
                    return 0.0
                u = (u - 0.2) / 0.8
            v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            v = self.lo + u * (self.hi - self.lo)
        return float(min(self.hi, max(self.lo, v)))  # no rounding past the field's range

    def gene(self, value: float) -> float:
        """The gene value in [0, 1] of a parameter value (inverse of :meth:`value`, clipped)."""
        if self.scale == "int":
            i = min(range(len(self.choices)), key=lambda k: abs(self.choices[k] - value))
            return (i + 0.5) / len(self.choices)
        if self.scale == "zero_or_log":
            if value <= 0:
                return 0.1
            v = (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
            return min(1.0, max(0.2, 0.2 + 0.8 * v))
        if self.scale == "log":
            v = (math.log(max(value, self.lo)) - math.log(self.lo)) / (
                math.log(self.hi) - math.log(self.lo)
            )
            return min(1.0, max(0.0, v))
        return min(1.0, max(0.0, (value - self.lo) / (self.hi - self.lo)))


_ROAD = ("traffic", "pedestrians")
#: The spec §12 genes (weights w1..w6 are the six elements of behaviours.weights).
GENES: tuple[Gene, ...] = (
    *(Gene(f"w{i + 1}", f"behaviours.weights[{i}]", 0.0, 1.0, "weight") for i in range(6)),
    Gene("d_r", "behaviours.d_r_m", 16.0, 96.0),
    Gene("n_s", "behaviours.n_s", 1, 4, "int", choices=(1, 2, 4)),
    Gene("d_b", "behaviours.d_b_m", 8.0, 48.0),
    Gene("r_ff", "behaviours.r_ff_m", 48.0, 320.0),
    Gene("r_dec", "behaviours.r_dec_m", 1.6, 9.6),
    Gene("d_p", "layers.environment.d_p_m2_s", 0.01, 5.0, "log", ("environment",)),
    Gene("rho_p", "layers.environment.rho_p_1_s", 1e-4, 1e-2, "zero_or_log", ("environment",)),
    Gene("delta_p", "layers.environment.delta_p", 0.3, 1.0, "lin", ("environment",)),
    Gene("delta_l1", "layers.{layer}.delta_l1", 0.3, 1.0, "lin", _ROAD),
    Gene("delta_l2", "layers.{layer}.delta_l2", 0.3, 1.0, "lin", _ROAD),
    Gene("s_off", "layers.{layer}.s_off_ratio", 0.0, 0.5, "lin", _ROAD),
    Gene("d_road", "layers.{layer}.d_road_m2_s", 0.05, 5.0, "log", _ROAD),
    Gene("d2", "layers.{layer}.d2_m2_s", 0.05, 5.0, "log", _ROAD),
    Gene("d_off", "layers.{layer}.d_off_m2_s", 0.0, 0.5, "lin", _ROAD),
    Gene("kappa", "layers.{layer}.kappa", 0.0, 1.0, "lin", _ROAD),
    Gene("rho_l2", "layers.{layer}.rho_l2_1_s", 1 / 600, 1 / 20, "log", _ROAD),
    Gene("dt_cars", "layers.{layer}.dt_cars_s", 1.0, 60.0, "log", _ROAD),
    Gene("r_cars", "layers.{layer}.r_cars_m", 2.0, 20.0, "lin", _ROAD),
)

#: Which swarm task a run task tunes (the plain area flies plain BB-SvA surveillance).
SWARM_TASK = {
    "traffic": "traffic",
    "pedestrians": "pedestrians",
    "environment": "environment",
    "surveillance": "environment",
}


def genes_for_task(task: str, names: Sequence[str] | None = None) -> tuple[Gene, ...]:
    """The genes of a run task, optionally restricted to ``names`` (``--genes``).

    Raises:
        ConfigError: an unknown gene name, or one that does not apply to the task.
    """
    swarm_task = SWARM_TASK[task]
    genes = tuple(g for g in GENES if "all" in g.tasks or swarm_task in g.tasks)
    if not names:
        return genes
    known = {g.name: g for g in genes}
    for n in names:
        if n not in known:
            raise ConfigError(
                "--genes", n, f"not a gene of the {task} task; known: {', '.join(known)}"
            )
    return tuple(g for g in genes if g.name in names)


def _swarm_value(swarm: Any, key: str) -> float:
    node = swarm
    for part in key.split("."):
        if part.endswith("]"):
            name, idx = part[:-1].split("[")
            node = getattr(node, name)[int(idx)]
        else:
            node = getattr(node, part)
    return float(node)


def default_vector(genes: Sequence[Gene], swarm: Any, task: str) -> NDArray[np.float64]:
    """Gene values (n,) of the scenario's current swarm parameters."""
    layer = SWARM_TASK[task]
    return np.array(
        [g.gene(_swarm_value(swarm, g.key.format(layer=layer))) for g in genes], dtype=float
    )


def decode(x: Sequence[float], genes: Sequence[Gene], swarm: Any, task: str) -> dict[str, Any]:
    """Gene vector (n,) -> {dotted swarm field: value}; weights normalised to sum 1.

    Genes not in ``genes`` keep the values of ``swarm`` (the scenario's swarm parameters).
    """
    layer = SWARM_TASK[task]
    weights = list(swarm.behaviours.weights)
    out: dict[str, Any] = {}
    touched_w = False
    for g, u in zip(genes, x, strict=True):
        v = g.value(u)
        if g.scale == "weight":
            weights[int(g.key.split("[")[1][:-1])] = v
            touched_w = True
        elif g.scale == "int":
            out[g.key.format(layer=layer)] = int(v)
        else:
            out[g.key.format(layer=layer)] = float(v)
    if touched_w:
        s = sum(weights)
        w = [1.0 / 6] * 6 if s <= 0 else [v / s for v in weights]
        out["behaviours.weights"] = [round(v, 6) for v in w]
    return out


def as_overrides(values: Mapping[str, Any]) -> list[str]:
    """{swarm field: value} -> ``--set swarm.field=value`` strings."""
    out = []
    for k, v in values.items():
        text = "[" + ", ".join(repr(float(e)) for e in v) + "]" if isinstance(v, list) else repr(v)
        out.append(f"swarm.{k}={text}")
    return out
