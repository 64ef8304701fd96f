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

from swarmcity.errors import ConfigError
from swarmcity.grid import SearchGrid
from swarmcity.layer_kernels import (
    _add_sources_nb,
    _concat_splits,
    _consume_owners_nb,
    _split_blocks_nb,
    _window_source_nb,
)
from swarmcity.params import LayerParams, RoadTaskParams
from swarmcity.pheromone import FtcsOperator, block_means, face_diffusion, max_face, step_epochs

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["TASKS", "LayerDef", "LayerSet", "add_sources", "build_layers", "epoch_update"]

#: Task names and their integer codes (``Swarm.task``).
TASKS: tuple[str, ...] = ("environment", "traffic", "pedestrians")

#: 3x3 stencil of a detection source (spec §4.2: s_car/9 at c* and its 8 neighbours).
_STENCIL = np.array([[di, dj] for di in (-1, 0, 1) for dj in (-1, 0, 1)], dtype=np.int64)

#: One entry of a layer's step window: (cells, lo, hi, c): the production of the window's
#: epochs lo..hi-1 (0-based) in the sorted unique flat fine ``cells`` is multiplied by c.
WindowEvent = tuple[IntArray, int, int, float]


@dataclass(frozen=True, eq=False)
class LayerDef:
    """One diffusing layer.

    Attributes:
        name: e.g. ``"traffic/L1"``.
        source: (nx, ny) fixed S, 1/s, or None for an S2-sourced layer (``s2_name``).
        s2_name: name of the source field (e.g. ``"traffic/S2"``) for L2 layers.
        op: the precomputed FTCS integrator over one step (``period`` epochs).
        delta: consumption on entry.
        init_from_age: phi(0) = S * a(0) (P and L1, spec §5.4) or 0 (L2).
        period: epochs per FTCS step (:func:`~swarmcity.pheromone.step_epochs`): the layer is
            integrated at the end of every ``period``-th epoch over the ``period`` epochs since.
    """

    name: str
    source: FloatArray | None
    s2_name: str | None
    op: FtcsOperator
    delta: float
    init_from_age: bool
    period: int = 1


@dataclass(eq=False)
class LayerSet:
    """Definitions plus state of all layers of the tasks present (spec §4.4).

    Attributes:
        defs: the diffusing layers.
        phi: name -> (M, nx, ny) concentrations.
        s2: S2 name -> (M, nx, ny) detection source fields, 1/s.
        f_idx: per owner, sorted unique flat fine-cell indices of F_{k-1} (sparse union mask).
        lambda_s: S2 name -> forgetting rate, 1/s.
        coarse: name -> (M, NI, NJ) search-cell means Phi of phi (spec §4), kept up to date by
            :func:`epoch_update` (block size ``k`` fine cells).
        epoch: number of epoch updates done.
        held: name -> per owner, the :data:`WindowEvent` s since the layer's last FTCS step
            (held cells and consumptions that scale the step's production, ``_step``).
        slot: (nx*ny,) int scratch of the window kernel, all -1 between calls.
        spans: name -> (M, nx, 2) int, each owner's FTCS row spans of the layer
            (:meth:`~swarmcity.pheromone.FtcsOperator.spans`: the cells with a face, a source
            or a value; the rest stay 0 and are not computed); widened where S2 sources are
            added. A layer without an entry is computed everywhere.
    """

    defs: list[LayerDef]
    phi: dict[str, FloatArray]
    s2: dict[str, FloatArray]
    f_idx: list[IntArray]
    lambda_s: dict[str, float] = field(default_factory=dict)
    consumption: str = "entry"
    k_delta_1_s: float = 1.0
    k: int = 1
    coarse: dict[str, FloatArray] = field(default_factory=dict)
    epoch: int = 0
    slot: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    held: dict[str, list[list[WindowEvent]]] = field(default_factory=dict)
    spans: dict[str, IntArray] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny) fine grid shape (needs a layer: :func:`epoch_update` asks only then)."""
        first = next(iter(self.phi.values()))
        return (int(first.shape[1]), int(first.shape[2]))

    @property
    def f_prev(self) -> BoolArray:
        """(M, nx, ny) bool dense view of F_{k-1} (built on demand; the state is ``f_idx``)."""
        out = np.zeros((len(self.f_idx), *self.shape), dtype=bool)
        for m, idx in enumerate(self.f_idx):
            out[m].reshape(-1)[idx] = True
        return out

    def refresh_coarse(self) -> None:
        """Recompute every search-cell mean from scratch (same order as the incremental path)."""
        for name, phi in self.phi.items():
            m, nx, ny = phi.shape
            out = self.coarse.get(name)
            if out is None or out.shape != (m, nx // self.k, ny // self.k):
                out = self.coarse[name] = np.zeros((m, nx // self.k, ny // self.k))
            for o in range(m):
                block_means(phi[o], self.k, out[o])


def _layer_def(
    name: str,
    source: FloatArray | None,
    s2_name: str | None,
    d_m2_s: FloatArray,
    rho_1_s: float,
    delta: float,
    init_from_age: bool,
    dl: float,
    t_b: float,
    max_step_epochs: int,
) -> LayerDef:
    """One layer over cell diffusion ``d_m2_s`` (nx, ny), m^2/s: its faces, its step period
    (the largest stable multiple of T_b, at most ``max_step_epochs``; spec §5.2) and its
    FTCS operator over that period."""
    dx, dy = face_diffusion(d_m2_s)
    period = step_epochs(t_b, max_face(dx, dy), dl, rho_1_s, max_step_epochs)
    op = FtcsOperator(dx, dy, dl, period * t_b, None, rho_1_s)
    return LayerDef(name, source, s2_name, op, delta, init_from_age, period)


def _road_defs(
    task: str,
    mask: BoolArray,
    valid_fine: BoolArray,
    p: RoadTaskParams,
    dl: float,
    t_b: float,
    max_step_epochs: int,
) -> list[LayerDef]:
    s1 = np.where(valid_fine, np.where(mask, 1.0, p.s_off_ratio), 0.0)
    d1 = np.where(valid_fine, np.where(mask, p.d_road_m2_s, p.d_off_m2_s), 0.0)
    ratio = p.d_off_m2_s / p.d_road_m2_s if p.d_road_m2_s > 0 else 0.0
    d2 = np.where(valid_fine, np.where(mask, p.d2_m2_s, p.d2_m2_s * ratio), 0.0)
    return [
        _layer_def(f"{task}/L1", s1, None, d1, 0.0, p.delta_l1, True, dl, t_b, max_step_epochs),
        _layer_def(
            f"{task}/L2",
            None,
            f"{task}/S2",
            d2,
            p.rho_l2_1_s,
            p.delta_l2,
            False,
            dl,
            t_b,
            max_step_epochs,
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
    diffusing: bool = True,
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
        diffusing: False for a strategy that reads no layer (``uses_layers``): only the S2
            source fields are kept (the metrics and the log use them); no P, L1 or L2.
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
            d_p = np.where(valid_fine, e.d_p_m2_s, 0.0)
            defs.append(
                _layer_def(
                    "environment/P",
                    s,
                    None,
                    d_p,
                    e.rho_p_1_s,
                    e.delta_p,
                    True,
                    dl,
                    epoch_s,
                    params.max_step_epochs,
                )
            )
        else:
            p = params.traffic if task == "traffic" else params.pedestrians
            mask = road if task == "traffic" else ped
            defs.extend(
                _road_defs(
                    task,
                    np.asarray(mask, bool),
                    valid_fine,
                    p,
                    dl,
                    epoch_s,
                    params.max_step_epochs,
                )
            )
            lam[f"{task}/S2"] = p.lambda_s_1_s
    shape = (n_owners, *grid.fine.shape)
    s2 = {d.s2_name: np.zeros(shape) for d in defs if d.s2_name is not None}
    if not diffusing:
        defs = []
    phi: dict[str, FloatArray] = {}
    for d in defs:
        if d.init_from_age and d.source is not None:
            phi[d.name] = np.broadcast_to(d.source * initial_age_s, shape).copy()
        else:
            phi[d.name] = np.zeros(shape)
    empty = [np.zeros(0, dtype=np.int64) for _ in range(n_owners)]
    ls = LayerSet(defs, phi, s2, empty, lam, params.consumption, params.k_delta_1_s, grid.k)
    for d in defs:
        live = phi[d.name][0] != 0
        if d.source is not None:
            live |= d.source != 0
        ls.spans[d.name] = np.broadcast_to(
            d.op.spans(live), (n_owners, grid.fine.shape[0], 2)
        ).copy()
    if not diffusing:
        ls.coarse = _NoLayers()
    ls.refresh_coarse()
    return ls


class _NoLayers(dict[str, FloatArray]):
    """The (empty) search-cell means of a strategy that reads no layer: asking for one says so."""

    def __missing__(self, name: str) -> FloatArray:
        raise ConfigError(
            "", "strategy",
            f"reads the layer {name!r} (ctx.coarse) but declares uses_layers = False, so the "
            "swarm keeps no layer; drop uses_layers = False from the strategy class",
        )  # fmt: skip


def add_sources(
    s2: FloatArray, cells: IntArray, s_obj_per_s: float = 1.0, spans: IntArray | None = None
) -> None:
    """Add s_obj/9 at each fine cell of ``cells`` (K, 2) and its 8 neighbours to ``s2`` (nx, ny).

    Spec §4.2 (excerpt §10.1.2: the source goes to the closest cell and the eight around it).
    Stencil cells outside the grid are dropped. In place; duplicates accumulate. ``spans``
    (nx, 2): the FTCS row spans of the layer S2 feeds, widened to the cells written.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if cells.size == 0:
        return
    sp = _NO_SPANS if spans is None else spans
    _add_sources_nb(s2, np.ascontiguousarray(cells), _STENCIL, s_obj_per_s / 9.0, sp)


_NO_SPANS = np.zeros((0, 2), dtype=np.int64)


def _index_lists(f_k: BoolArray | Sequence[IntArray], n_owners: int) -> list[IntArray]:
    """Per owner sorted unique flat indices of a union mask given dense (M, nx, ny) or sparse."""
    if isinstance(f_k, np.ndarray):
        return [np.flatnonzero(f_k[m]) for m in range(n_owners)]
    # the same object for an int64 array (np.asarray copies an array numba returned): owners
    # that share one F_k array share its split (_owner_updates)
    return [x if _is_int64(x) else np.ascontiguousarray(x, dtype=np.int64) for x in f_k]


def _is_int64(x: object) -> bool:
    return isinstance(x, np.ndarray) and x.dtype == np.int64 and x.flags.c_contiguous


def epoch_update(
    layers: LayerSet,
    f_k: BoolArray | Sequence[IntArray],
    sources: dict[str, list[IntArray]] | None = None,
    epoch_s: float = 0.5,
) -> None:
    """Per-epoch update of every owner's maps (spec §5.3), in place.

    Args:
        layers: the layer set; ``layers.f_idx`` holds F_{k-1} and is replaced by F_k.
        f_k: union footprint F_k of each owner: (M, nx, ny) bool, or per owner a sorted unique
            array of flat fine-cell indices (the swarm's sparse form).
        sources: S2 name -> per owner list of (K, 2) fine cells of accepted detection sources.
        epoch_s: T_b, s (for forgetting and continuous consumption).

    Steps: 1. integrate with S_eff = S (1 - H), H = F_{k-1} & F_k; 2. consume on entry
    E = F_k & ~F_{k-1} (or continuously under F_k); 3. add sources to S2; 4. store F_k.

    A layer whose stable step spans several epochs (``LayerDef.period`` > 1, spec §5.2) is
    integrated at the end of every period-th epoch over the whole period, its source off in
    each cell for the epochs that cell was held; consumption and sources stay per epoch. S2
    is taken as it is at the step (a source added within the period counts from its start).

    Sparse implementation (the values of the dense masks): S^eff is S with the H cells
    temporarily scaled (set to 0, S * 0 = 0 exactly, when held for the whole step), the FTCS
    kernel runs in place with sources and evaporation fused and writes the search-cell means;
    consumption touches only the E (or F_k) cells and the means of their blocks are recomputed
    in the same summation order.
    """
    m_own = len(layers.f_idx)
    cur = _index_lists(f_k, m_own)
    if layers.defs:  # none for a strategy that reads no layer (build_layers ``diffusing``)
        if not layers.held:
            layers.held = {d.name: [[] for _ in range(m_own)] for d in layers.defs}
        ny = layers.shape[1]
        if layers.slot.shape[0] != ny * layers.shape[0]:
            layers.slot = np.full(ny * layers.shape[0], -1, dtype=np.int64)
        fac = float(np.exp(-layers.k_delta_1_s * epoch_s))
        _owner_updates(layers, cur, ny, layers.k, fac)
    for name, s2 in layers.s2.items():
        lam = layers.lambda_s.get(name, 0.0)
        if lam > 0:
            s2 *= np.exp(-lam * epoch_s)
        if sources and name in sources:
            # the spans of the layer this S2 feeds (one per task in build_layers; should two
            # share it, they are computed everywhere: one call widens one set of spans)
            fed = [d.name for d in layers.defs if d.s2_name == name]
            if len(fed) > 1:
                for f in fed:
                    layers.spans.pop(f, None)
            sp = layers.spans.get(fed[0]) if len(fed) == 1 else None
            for m, cells in enumerate(sources[name]):
                add_sources(s2[m], cells, 1.0, None if sp is None else sp[m])
    layers.f_idx = cur
    layers.epoch += 1


def _step(
    d: LayerDef,
    phi: FloatArray,
    src: FloatArray,
    windows: list[list[WindowEvent]],
    k: int,
    means: FloatArray,
    slot: IntArray,
    spans: IntArray | None = None,
) -> None:
    """One FTCS step of every owner's layer ``phi`` (M, nx, ny) over its ``d.period`` epochs,
    in place, in one kernel call (``src`` (1, nx, ny) shared by the owners or (M, nx, ny)).

    Each cell named in owner m's ``windows[m]`` gets S^eff = S * (mean over the period's epochs
    of its production weight): weights start at 1; a cell held at epoch e (observed at both of
    its ends; spec §5.3 S^eff = S (1 - H)) has weight 0 at e; a consumption phi <- c phi at
    epoch e before the step multiplies the weights of epochs 1..e by c (it would have taken that
    share of their production). With D = 0 this is exactly the per-epoch update; period 1 gives
    S (1 - H). These cells are the kernel's per-owner source overrides
    (:func:`_window_source_nb`; ``slot`` its all -1 scratch, nx*ny int); owners whose windows
    hold the same events over a shared source share one set. The kernel also writes the means
    (M, nx/k, ny/k). ``spans``: the owners' row spans of the layer (``LayerSet.spans``, (M, nx,
    2)), None = every cell.
    """
    shared_src = src.shape[0] == 1
    done: dict[tuple[object, ...], tuple[IntArray, FloatArray]] = {}
    parts: list[tuple[IntArray, FloatArray]] = []
    for m, window in enumerate(windows):
        key = (m * (not shared_src), *((id(ev[0]), *ev[1:]) for ev in window))
        if (hit := done.get(key)) is None:
            cells = np.concatenate([ev[0] for ev in window]) if len(window) > 1 else window[0][0]
            starts = np.zeros(len(window) + 1, dtype=np.int64)
            np.cumsum([ev[0].shape[0] for ev in window], out=starts[1:])
            lo = np.array([ev[1] for ev in window], dtype=np.int64)
            hi = np.array([ev[2] for ev in window], dtype=np.int64)
            c = np.array([ev[3] for ev in window], dtype=np.float64)
            flat = src[0 if shared_src else m].reshape(-1)
            hit = done[key] = _window_source_nb(flat, cells, starts, lo, hi, c, d.period, slot)
        parts.append(hit)
    o_start = np.zeros(len(parts) + 1, dtype=np.int64)
    np.cumsum([p[0].shape[0] for p in parts], out=o_start[1:])
    o_idx = np.concatenate([p[0] for p in parts])
    o_val = np.concatenate([p[1] for p in parts])
    d.op.advance(phi, src, k, means, spans, (o_start, o_idx, o_val))


def _owner_updates(layers: LayerSet, cur: list[IntArray], ny: int, k: int, fac: float) -> None:
    """Steps 1-2 of :func:`epoch_update` for every owner: split F_k into H = F_{k-1} & F_k and
    the touched cells (E = F_k & ~F_{k-1} on entry, F_k when continuous), integrate each layer
    whose step ends at this epoch (:func:`_step`, every owner in one call), consume the
    touched cells (:func:`_consume_nb`) and recompute the search-cell means of their blocks.
    Owners with the same F_{k-1} and F_k arrays (with lossless radio, all of them) share one
    split."""
    entry = layers.consumption == "entry"
    nbj = ny // k
    n_blocks = (layers.shape[0] // k) * nbj
    splits: dict[tuple[int, int], tuple[IntArray, IntArray, IntArray, IntArray]] = {}
    per_owner = []
    for m in range(len(cur)):
        prev, fk = layers.f_idx[m], cur[m]
        if not _is_int64(prev):
            prev = np.ascontiguousarray(prev, dtype=np.int64)
        if (hit := splits.get((id(layers.f_idx[m]), id(fk)))) is None:
            n = fk.shape[0]
            h_buf = np.empty(n, dtype=np.int64)
            t_buf = np.empty(n, dtype=np.int64)
            bi_buf = np.empty(n, dtype=np.int64)
            bj_buf = np.empty(n, dtype=np.int64)
            nh, nt, nb = _split_blocks_nb(
                fk, prev, entry, ny, k, nbj, n_blocks, h_buf, t_buf, bi_buf, bj_buf
            )
            hit = (h_buf[:nh], t_buf[:nt], bi_buf[:nb], bj_buf[:nb])
            splits[(id(layers.f_idx[m]), id(fk))] = hit
        per_owner.append(hit)
    cat = _concat_splits(per_owner)
    for d in layers.defs:
        phis, coarse, windows = layers.phi[d.name], layers.coarse[d.name], layers.held[d.name]
        e = layers.epoch % d.period + 1  # position of this epoch in the layer's step
        for m, (h, _, _, _) in enumerate(per_owner):
            windows[m].append((h, e - 1, e, 0.0))
        if e == d.period:
            if d.s2_name is not None:
                src = layers.s2[d.s2_name]
            else:
                assert d.source is not None
                src = d.source[None]
            _step(d, phis, src, windows, k, coarse, layers.slot, layers.spans.get(d.name))
            for window in windows:
                window.clear()
        if entry:
            if d.delta <= 0.0:
                continue
            c = max(0.0, 1.0 - d.delta)
        else:
            c = fac
        if e < d.period:
            for m, (_, touched, _, _) in enumerate(per_owner):
                if touched.shape[0]:
                    windows[m].append((touched, 0, e, c))
        _consume_owners_nb(phis, k, coarse, *cat, c == 0.0, c)
