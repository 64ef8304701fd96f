"""Task pheromone layers and their per-epoch update (spec algorithm.md §4, §5.3, §5.4).

Layers (names are the keys of ``Swarm.maps()``):

- ``environment/P``: uniform source S_P = 1 on valid cells, diffusion D_P (excerpt §10.1.2, §4.1).
- ``traffic/L1``, ``pedestrians/L1``: road-aware surveillance, S = 1 on the mask and S_off
  elsewhere, D = D_road / D_off (excerpt §10.1.2: two cell types with their own S and D).
- ``traffic/L2``, ``pedestrians/L2``: detection-sourced, S = S2 (``traffic/S2``...), D2 on the
  mask, D2 * D_off/D_road elsewhere, evaporation rho_L2 (design choice, spec §4.2).

State arrays are stacks over map owners: (M, nx, ny), M = 1 for the shared map (§6.5) or N.
The update is a pure function of (state, previous and current union footprints, sources).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarmcity.grid import SearchGrid
from swarmcity.params import LayerParams, RoadTaskParams
from swarmcity.pheromone import FtcsOperator, consume, face_diffusion

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["TASKS", "LayerDef", "LayerSet", "add_sources", "build_layers", "epoch_update"]

#: Task names and their integer codes (``Swarm.task``).
TASKS: tuple[str, ...] = ("environment", "traffic", "pedestrians")

#: 3x3 stencil of a detection source (spec §4.2: s_car/9 at c* and its 8 neighbours).
_STENCIL = np.array([[di, dj] for di in (-1, 0, 1) for dj in (-1, 0, 1)], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class LayerDef:
    """One diffusing layer.

    Attributes:
        name: e.g. ``"traffic/L1"``.
        source: (nx, ny) fixed S, 1/s, or None for an S2-sourced layer (``s2_name``).
        s2_name: name of the source field (e.g. ``"traffic/S2"``) for L2 layers.
        op: the precomputed FTCS integrator over one epoch.
        delta: consumption on entry.
        init_from_age: phi(0) = S * a(0) (P and L1, spec §5.4) or 0 (L2).
    """

    name: str
    source: FloatArray | None
    s2_name: str | None
    op: FtcsOperator
    delta: float
    init_from_age: bool


@dataclass(eq=False)
class LayerSet:
    """Definitions plus state of all layers of the tasks present (spec §4.4).

    Attributes:
        defs: the diffusing layers.
        phi: name -> (M, nx, ny) concentrations.
        s2: S2 name -> (M, nx, ny) detection source fields, 1/s.
        f_prev: (M, nx, ny) bool, F_{k-1} of each owner.
        lambda_s: S2 name -> forgetting rate, 1/s.
    """

    defs: list[LayerDef]
    phi: dict[str, FloatArray]
    s2: dict[str, FloatArray]
    f_prev: BoolArray
    lambda_s: dict[str, float] = field(default_factory=dict)
    consumption: str = "entry"
    k_delta_1_s: float = 1.0


def _road_defs(
    task: str, mask: BoolArray, valid_fine: BoolArray, p: RoadTaskParams, dl: float, t_b: float
) -> list[LayerDef]:
    s1 = np.where(valid_fine, np.where(mask, 1.0, p.s_off_ratio), 0.0)
    d1 = np.where(valid_fine, np.where(mask, p.d_road_m2_s, p.d_off_m2_s), 0.0)
    ratio = p.d_off_m2_s / p.d_road_m2_s if p.d_road_m2_s > 0 else 0.0
    d2 = np.where(valid_fine, np.where(mask, p.d2_m2_s, p.d2_m2_s * ratio), 0.0)
    dx1, dy1 = face_diffusion(d1)
    dx2, dy2 = face_diffusion(d2)
    return [
        LayerDef(f"{task}/L1", s1, None, FtcsOperator(dx1, dy1, dl, t_b), p.delta_l1, True),
        LayerDef(
            f"{task}/L2",
            None,
            f"{task}/S2",
            FtcsOperator(dx2, dy2, dl, t_b, None, p.rho_l2_1_s),
            p.delta_l2,
            False,
        ),
    ]


def build_layers(
    grid: SearchGrid,
    road: BoolArray,
    ped: BoolArray,
    tasks: Sequence[str],
    params: LayerParams,
    epoch_s: float,
    n_owners: int,
    initial_age_s: FloatArray,
) -> LayerSet:
    """Build the layers of the tasks present and their initial state (spec §4, §5.4).

    Args:
        grid: the search grid (fine geometry, masks).
        road, ped: (nx, ny) bool task masks.
        tasks: task names present in the swarm (any of :data:`TASKS`).
        params: layer parameters.
        epoch_s: T_b, s.
        n_owners: M, number of map copies (1 shared, N per agent).
        initial_age_s: (nx, ny) a(0), s (metrics.md §1).
    """
    dl = grid.dl_m
    # Cells of valid search cells (spec §4.1 "source on valid cells") and flyable.
    valid_fine = np.repeat(np.repeat(grid.valid, grid.k, 0), grid.k, 1) & grid.flyable
    defs: list[LayerDef] = []
    lam: dict[str, float] = {}
    present = [t for t in TASKS if t in set(tasks)]
    for task in present:
        if task == "environment":
            e = params.environment
            s = np.where(valid_fine, 1.0, 0.0)
            dx, dy = face_diffusion(np.where(valid_fine, e.d_p_m2_s, 0.0))
            op = FtcsOperator(dx, dy, dl, epoch_s, None, e.rho_p_1_s)
            defs.append(LayerDef("environment/P", s, None, op, e.delta_p, True))
        else:
            p = params.traffic if task == "traffic" else params.pedestrians
            mask = road if task == "traffic" else ped
            defs.extend(_road_defs(task, np.asarray(mask, bool), valid_fine, p, dl, epoch_s))
            lam[f"{task}/S2"] = p.lambda_s_1_s
    shape = (n_owners, *grid.fine.shape)
    phi: dict[str, FloatArray] = {}
    s2: dict[str, FloatArray] = {}
    for d in defs:
        if d.init_from_age and d.source is not None:
            phi[d.name] = np.broadcast_to(d.source * initial_age_s, shape).copy()
        else:
            phi[d.name] = np.zeros(shape)
        if d.s2_name is not None:
            s2[d.s2_name] = np.zeros(shape)
    return LayerSet(
        defs, phi, s2, np.zeros(shape, dtype=bool), lam, params.consumption, params.k_delta_1_s
    )


def add_sources(s2: FloatArray, cells: IntArray, s_obj_per_s: float = 1.0) -> None:
    """Add s_obj/9 at each fine cell of ``cells`` (K, 2) and its 8 neighbours to ``s2`` (nx, ny).

    Spec §4.2 (excerpt §10.1.2: the source goes to the closest cell and the eight around it).
    Stencil cells outside the grid are dropped. In place; duplicates accumulate.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if cells.size == 0:
        return
    allc = (cells[:, None, :] + _STENCIL[None, :, :]).reshape(-1, 2)
    nx, ny = s2.shape
    ok = (allc[:, 0] >= 0) & (allc[:, 0] < nx) & (allc[:, 1] >= 0) & (allc[:, 1] < ny)
    allc = allc[ok]
    np.add.at(s2, (allc[:, 0], allc[:, 1]), s_obj_per_s / 9.0)


def epoch_update(
    layers: LayerSet,
    f_k: BoolArray,
    sources: dict[str, list[IntArray]] | None = None,
    epoch_s: float = 0.5,
) -> None:
    """Per-epoch update of every owner's maps (spec §5.3), in place.

    Args:
        layers: the layer set; ``layers.f_prev`` holds F_{k-1} and is replaced by ``f_k``.
        f_k: (M, nx, ny) bool union footprint F_k of each owner.
        sources: S2 name -> per owner list of (K, 2) fine cells of accepted detection sources.
        epoch_s: T_b, s (for forgetting and continuous consumption).

    Steps: 1. integrate with S_eff = S (1 - H), H = F_{k-1} & F_k; 2. consume on entry
    E = F_k & ~F_{k-1} (or continuously under F_k); 3. add sources to S2; 4. store F_k.
    """
    f_prev = layers.f_prev
    not_h = ~(f_prev & f_k)
    entry = f_k & ~f_prev
    for d in layers.defs:
        phi = layers.phi[d.name]
        src = layers.s2[d.s2_name] if d.s2_name is not None else d.source
        assert src is not None
        d.op(phi, src * not_h)  # S^eff = S (1 - H), broadcast over owners
        if layers.consumption == "entry":
            consume(phi, entry, d.delta)
        else:
            phi[f_k] *= np.exp(-layers.k_delta_1_s * epoch_s)
    for name, s2 in layers.s2.items():
        lam = layers.lambda_s.get(name, 0.0)
        if lam > 0:
            s2 *= np.exp(-lam * epoch_s)
        if sources and name in sources:
            for m, cells in enumerate(sources[name]):
                add_sources(s2[m], cells)
    layers.f_prev = f_k.copy()
