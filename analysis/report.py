"""Everything about one run, computed from the ground truth and detections of its log.

:func:`compute_report` takes a :class:`~analysis.loader.LogData` and returns a plain nested dict
(JSON-ready: floats, ints, strings, None for undefined values); :func:`format_report` renders it as
a readable table. The run's self-reported ``/metrics`` are only compared, never used.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from analysis import fields as F
from analysis import heatmap as H
from analysis import metrics as M
from analysis import operations as O
from analysis.logdata import KindData, LogData
from bridge.log import topics as T
from swarmcity import health as HL
from swarmcity.ages import a_min_s, initial_ages
from swarmcity.errors import InputError
from swarmcity.modes import Mode

__all__ = [
    "age_series",
    "compute_report",
    "field_maps",
    "format_report",
    "health_of",
    "heat_maps",
]

_FIELD_TOPICS = {"temperature": "°C", "humidity": "%RH", "pollution": "µg/m³"}


def _f(x: Any) -> float | None:
    """JSON-friendly float (None for NaN/inf)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _params(d: LogData) -> dict[str, float]:
    return {
        "footprint_radius_m": float(
            d.param(["swarm.sensing.footprint_radius_m", "footprint_radius_m"], 10.0)
        ),
        "speed_m_s": float(d.param(["swarm.motion.speed_m_s", "speed_m_s"], 5.0)),
        "safety_radius_m": float(d.param(["safety_radius_m", "r_s_m"], 4.0)),
        "e0": float(d.param(["swarm.sensing.e0", "e0"], 0.6)),
    }


def _window_part(
    d: LogData, kind: KindData, mask_name: str, window_s: float, p: dict[str, float]
) -> dict[str, Any]:
    s = M.window_efficiency(d.t_s, kind.present, kind.detected, window_s, d.t_end_s)
    grid = d.grid()
    mask = d.mask(mask_name) & grid.area[: d.geometry.shape[0], : d.geometry.shape[1]]
    a_m = float(mask.sum()) * d.geometry.cell_m**2
    bound = M.eta_max(d.n_drones, p["footprint_radius_m"], p["speed_m_s"], window_s, a_m)
    f_m = M.mask_footprint_fraction(mask, d.geometry.cell_m, p["footprint_radius_m"])
    tight = bound * f_m if math.isfinite(f_m) else math.nan
    final = s.eta_final(600.0, d.t_end_s)
    mean = s.eta_mean(300.0)
    n_det = np.bincount(
        kind.detected_drone.values[kind.detected_drone.values >= 0], minlength=d.n_drones
    )
    return {
        "eta_final": _f(final),
        "eta_mean": _f(mean),
        "n_windows": len(s.eta),
        "objects_seen_total": len(kind.names),
        "mean_present": _f(np.mean(s.n_present)) if len(s.eta) else None,
        "mask_area_m2": a_m,
        "eta_max": _f(bound),
        "f_M": _f(f_m),
        "eta_max_tight": _f(tight),
        "eta_final_over_max": _f(final / bound) if bound else None,
        "eta_final_over_max_tight": _f(final / tight) if tight else None,
        "detections_total": len(kind.detected.values),
        "detections_per_drone": [int(v) for v in n_det[: d.n_drones]],
        "series": {"start_s": s.start_s.tolist(), "eta": [_f(v) for v in s.eta]},
    }


def heat_maps(
    d: LogData, kind: KindData, task: str, mask_name: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """The maps Q_heat compares (metrics.md §3), on the search cells.

    Returns:
        (G truth density (NI, NJ), R reconstruction (NI, NJ), comparison cells (NI, NJ) bool,
        A_M mask area per cell (NI, NJ) m², which S2 was used).
    """
    grid = d.grid()
    mask = d.mask(mask_name)
    area, comp = H.comparison_cells(grid, mask)
    t_burn = H.truth_burn_in_s(d.t_s)
    g = H.truth_density(grid, area, d.t_s, kind.present_xy_m, t_burn)
    snap = d.final_maps.get(f"{task}/S2")
    if snap is not None and tuple(snap.geometry.shape) <= grid.fine.shape:
        s2, source = np.asarray(snap.values, dtype=np.float64), "logged S2"
    else:
        s2 = H.rebuild_s2(d.geometry, d.t_s, kind.detected_xy_m)
        source = "S2 rebuilt from detections (R_cars, Δt_cars defaults)"
    r = H.reconstruction(grid, s2, area)
    return g, r, comp, area, source


def _heat_part(d: LogData, kind: KindData, task: str, mask_name: str, p: dict[str, float]) -> dict:
    grid = d.grid()
    g, r, comp, _area, source = heat_maps(d, kind, task, mask_name)
    q = H.heat_score(r, g, comp)
    r_obs, _ = H.observed_density(
        grid,
        d.mask(mask_name),
        d.t_s,
        d.drone_xy_m,
        d.sensing,
        p["footprint_radius_m"],
        kind.distinct_detected_xy(),
        H.truth_burn_in_s(d.t_s),
        seen=d.seen(p["footprint_radius_m"]),
    )
    q_obs = H.heat_score(r_obs, g, comp)
    return {
        "q_heat": _f(q.q),
        "p_value": _f(q.p_value),
        "n_cells": q.n_cells,
        "map": source,
        "q_heat_obs": _f(q_obs.q),
        "p_value_obs": _f(q_obs.p_value),
        "n_cells_obs": q_obs.n_cells,
        "coverage_obs": _f(q_obs.coverage),
    }


def age_series(d: LogData, mask_name: str | None = None) -> M.AgeSeries | None:
    """The information age of the flyable cells (or of a task mask) observed by the drones'
    footprints over the log (metrics.md §1); None if there is nothing to compute it on."""
    p = _params(d)
    grid = d.grid()
    cells = grid.flyable.copy()
    if mask_name is not None:
        cells &= _pad(d.mask(mask_name), grid.fine.shape)
    area = float(cells.sum()) * grid.dl_m**2
    if area == 0 or d.n_drones == 0 or len(d.t_s) == 0:
        return None
    amin = a_min_s(area, p["footprint_radius_m"], p["speed_m_s"], d.n_drones)
    # The run stores its initial ages a(0) in the city_rasters attachment (``initial_age_s``),
    # the same array the swarm's pheromones and the online metric started from. Logs without
    # it get a fresh draw of the same distribution (E(0) = E0 holds either way).
    stored = d.rasters.get("initial_age_s")
    if stored is not None and mask_name is None:
        ages0 = _pad_float(np.asarray(stored, dtype=np.float64), grid.fine.shape)
    else:
        rng = np.random.default_rng(np.random.SeedSequence(int(d.run.seed)).spawn(4)[3])
        ages0 = (
            _pad_float(np.asarray(stored, dtype=np.float64), grid.fine.shape)
            if stored is not None
            else initial_ages(grid, amin, p["e0"], rng)
        )
    if mask_name is not None:
        ages0 = np.where(cells, ages0, 0.0)
        m = ages0[cells].mean() if cells.any() else 0.0
        ages0 = ages0 * ((amin / p["e0"]) / m) if m > 0 else ages0
    xy = _pad_xy(d.drone_xy_m)
    return M.age_efficiency(
        grid.fine,
        cells,
        ages0,
        amin,
        d.t_s,
        xy,
        d.sensing & np.isfinite(d.drone_xy_m).all(-1),
        p["footprint_radius_m"],
        seen=d.seen(p["footprint_radius_m"]) if mask_name is None else None,
        tail_last_only=True,
    )


def _age_part(d: LogData, p: dict[str, float], mask_name: str | None) -> dict[str, Any]:
    s = age_series(d, mask_name)
    if s is None:
        return {}
    grid = d.grid()
    cells = grid.flyable.copy()
    if mask_name is not None:
        cells &= _pad(d.mask(mask_name), grid.fine.shape)
    amin = s.a_min_s
    return {
        "a_min_s": amin,
        "area_m2": float(cells.sum()) * grid.dl_m**2,
        "E_final": _f(s.e_final()),
        "E_mean": _f(s.e_mean()),
        "t_burn_s": 5 * amin,
        "mean_age_over_a_min": _f(s.mean_age_s[-1] / amin) if len(s.mean_age_s) else None,
        "max_age_over_a_min": _f(s.max_over_a_min()),
        "p95_age_over_a_min": _f(s.p95_over_a_min()),
        "series": {"t_s": s.t_s[::10].tolist(), "E": [_f(v) for v in s.efficiency[::10]]},
        "at_100s": _at_hundreds(s),
    }


def _at_hundreds(s: M.AgeSeries) -> dict[str, list[Any]]:
    """E(t) at t = 100, 200, ... s (the dissertation's instants): for each, the last sample at
    or before it, kept if at most 1 s before (``t_s`` the sample times: 599 s for a 600 s run,
    whose last sensing instant is 599.5 s)."""
    marks = np.arange(100.0, s.t_end_s + 100.0, 100.0)
    idx = np.searchsorted(s.t_s, marks + M.EDGE_EPS_S, side="right") - 1
    keep = (idx >= 0) & (marks - s.t_s[np.maximum(idx, 0)] <= 1.0 + M.EDGE_EPS_S)
    e = s.efficiency
    return {
        "t_mark_s": marks[keep].tolist(),
        "t_s": s.t_s[idx[keep]].tolist(),
        "E": [_f(e[i]) for i in idx[keep]],
    }


def _pad(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape, dtype=bool)
    out[: mask.shape[0], : mask.shape[1]] = mask
    return out


def _pad_float(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape, dtype=np.float64)
    out[: a.shape[0], : a.shape[1]] = a
    return out


def _pad_xy(xy: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(xy), xy, -1e9)


#: Environment fields: name -> unit.
FIELD_UNITS = _FIELD_TOPICS


def field_maps(d: LogData, name: str) -> tuple[T.GridSnapshot, np.ndarray, F.FieldScore] | None:
    """(last truth snapshot, field reconstructed from the samples on its grid, score) of an
    environment field, or None if the log has no truth or no finite samples of it."""
    snaps = d.truth_env.get(name)
    vals = d.env_values.get(name)
    if not snaps or vals is None or not np.isfinite(vals).any():
        return None
    truth = snaps[-1]
    est = F.reconstruct_field(truth.geometry, d.env_xy_m, vals)
    return truth, est, F.field_score(est, np.asarray(truth.values, dtype=np.float64))


def _field_part(d: LogData) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, unit in _FIELD_TOPICS.items():
        fm = field_maps(d, name)
        if fm is None:
            continue
        truth, _est, sc = fm
        out[name] = {
            "unit": unit,
            "rmse": _f(sc.rmse),
            "pearson": _f(sc.pearson),
            "spearman": _f(sc.spearman),
            "n_cells": sc.n_cells,
            "truth_std": _f(sc.truth_std),
            "truth_t_s": float(truth.t_s),
        }
    return out


def _ops_part(d: LogData, p: dict[str, float]) -> dict[str, Any]:
    dt = d.epoch_s
    mode = d.mode
    dur = O.mode_durations_s(mode, dt)
    swaps = O.battery_swaps(mode)
    waits = O.queue_waits_s(mode, dt)
    airborne = O.airborne_drones(mode, d.drone_xy_m)
    sep = O.log_separation(mode, d.drone_xy_m, p["safety_radius_m"], dt)
    ev_swaps = sum(1 for e in d.events if e.kind == "battery_exchange")
    return {
        "airborne_fraction": _f(airborne.mean()) if airborne.size else None,
        "sensing_fraction": _f(d.sensing.mean()) if d.sensing.size else None,
        "battery_swaps": int(swaps.sum()),
        "battery_swaps_per_drone": swaps.tolist(),
        "battery_exchange_events": ev_swaps,
        "time_returning_s": _f(dur["RETURN"].sum()),
        "time_queued_s": _f(dur["QUEUED"].sum()),
        "mean_queue_wait_s": _f(waits.mean()) if len(waits) else None,
        "drones_lost": int((mode[-1] == Mode.LOST).sum()) if len(mode) else 0,
        "min_separation_m": _f(sep.min_distance_m),
        "safety_radius_m": p["safety_radius_m"],
        "violations": sep.violations,
        "collisions": sep.collisions,
        "instants_under_1m": sep.instants_under_collision,
        "time_under_safety_s": _f(sep.time_under_safety_s),
    }


def health_of(d: LogData) -> HL.RunHealth | None:
    """The figures of the run's warnings (:mod:`swarmcity.health`) from the log: its instants
    through the same :class:`~swarmcity.health.HealthTracker` as the run; None without drones."""
    if d.n_drones == 0 or len(d.t_s) == 0:
        return None
    p = _params(d)
    grid = d.grid()
    road = _pad(d.mask("road"), grid.fine.shape) & grid.area
    tr = HL.HealthTracker(road, grid.dl_m, d.n_drones, p["footprint_radius_m"], p["speed_m_s"])
    seen = d.seen(p["footprint_radius_m"])
    mode = d.mode
    airborne = (mode >= 0) & (mode != Mode.LANDED) & (mode != Mode.LOST)
    dt = d.epoch_s
    xy = d.drone_xy_m
    for i in range(len(d.t_s)):
        tr.observe(xy[i], d.sensing[i], airborne[i], seen.row(i), dt)
    tele = [e.data.get("teleports") for e in d.events if e.kind == "traffic_summary"]
    teleports = int(tele[-1]) if tele and tele[-1] is not None else None
    return tr.health(d.t_end_s - float(d.t_s[0]), teleports)


def _health_part(d: LogData) -> dict[str, Any]:
    h = health_of(d)
    if h is None:
        return {}
    return {
        "road_observed_fraction": _f(h.road_observed_fraction),
        "coverable_fraction": _f(h.coverable_fraction),
        "drone_spread_m": [_f(v) for v in h.drone_spread_m],
        "drone_sensing_s": [_f(v) for v in h.drone_sensing_s],
        "min_separation_m": _f(h.min_separation_m),
        "pairs_under_1m": h.pairs_under_1m,
        "teleports": h.teleports,
        "warnings": HL.run_warnings(h),
    }


def _self_reported(d: LogData, eta_series: dict[str, Any], key: str) -> dict[str, Any] | None:
    vals = [(m.t_start_s, m.values.get(key)) for m in d.metrics if key in m.values]
    if not vals:
        return None
    mine = dict(zip(eta_series["start_s"], eta_series["eta"], strict=True))
    diffs = [abs(v - mine[t]) for t, v in vals if v is not None and mine.get(t) is not None]
    return {
        "windows": len(vals),
        "matched": len(diffs),
        "max_abs_diff": _f(max(diffs)) if diffs else None,
    }


def compute_report(d: LogData, window_s: float = 30.0, age: bool = True) -> dict[str, Any]:
    """All metrics of one run (metrics.md §1-§4), from the log's truth and detections.

    The dict carries the time series each figure summarises: ``cars.series`` and
    ``pedestrians.series`` (η per window of ``window_s``), ``age.series`` (E(t) every 10 s).

    Raises:
        InputError: ``window_s`` is not a positive finite number of seconds.
    """
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
        raise InputError(f"window_s = {window_s!r}: the window T_w must be a positive number of s")
    p = _params(d)
    task = d.run.task
    rep: dict[str, Any] = {
        "run": {
            "path": d.path,
            "seed": d.run.seed,
            "strategy": d.run.strategy,
            "task": task,
            "n_drones": d.n_drones,
            "configured_duration_s": d.run.duration_s,
            "covered_from_s": _f(d.t_s[0]) if len(d.t_s) else None,
            "covered_to_s": d.t_end_s,
            "n_instants": len(d.t_s),
            "status": d.run_end.status if d.run_end else "truncated",
            "window_s": float(window_s),
            **p,
        },
        "warnings": list(d.warnings),
    }
    rep["cars"] = _window_part(d, d.cars, "road", window_s, p)
    rep["pedestrians"] = _window_part(d, d.pedestrians, "ped", window_s, p)
    rep["cars"]["heat"] = _heat_part(d, d.cars, "traffic", "road", p)
    rep["pedestrians"]["heat"] = _heat_part(d, d.pedestrians, "pedestrians", "ped", p)
    if age:
        rep["age"] = _age_part(d, p, None)
    rep["fields"] = _field_part(d)
    rep["operations"] = _ops_part(d, p)
    rep["health"] = _health_part(d)
    rep["warnings"] = rep["warnings"] + rep["health"].get("warnings", [])
    rep["self_reported"] = {
        "eta_cars": _self_reported(d, rep["cars"]["series"], "eta_cars"),
        "eta_pedestrians": _self_reported(d, rep["pedestrians"]["series"], "eta_pedestrians"),
    }
    return rep


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _window_lines(
    kinds: list[tuple[str, dict[str, Any], int]],
    c: dict[str, Any],
    pd: dict[str, Any],
    window_s: float,
) -> list[str]:
    lines: list[str] = []
    lines.append(
        f"{f'window efficiency (T_w = {window_s:g} s)':34s} "
        + " ".join(f"{name:>{w}s}" for name, _, w in kinds)
    )
    rows = [
        ("η_final (last 600 s)", "eta_final"),
        ("η_mean (after 300 s)", "eta_mean"),
        ("windows", "n_windows"),
        ("objects present per window", "mean_present"),
        ("η_max (bound)", "eta_max"),
        ("η_max · f_M (tight bound)", "eta_max_tight"),
        ("η_final / η_max", "eta_final_over_max"),
        ("η_final / (η_max · f_M)", "eta_final_over_max_tight"),
        ("detections", "detections_total"),
    ]
    for label, key in rows:
        cells = " ".join(f"{_fmt(part.get(key)):>{w}s}" for _, part, w in kinds)
        lines.append(f"  {label:32s} {cells}")
    for label, key in [
        ("Q_heat (map vs truth)", "q_heat"),
        ("  cells", "n_cells"),
        ("Q_heat^obs (reference)", "q_heat_obs"),
        ("  coverage", "coverage_obs"),
    ]:
        cells = " ".join(f"{_fmt(part['heat'].get(key)):>{w}s}" for _, part, w in kinds)
        lines.append(f"  {label:32s} {cells}")
    lines.append(f"  {'map used':32s} {kinds[0][1]['heat']['map']}")
    missing = [
        name for name, part in (("cars", c), ("pedestrians", pd)) if not part.get("mean_present")
    ]
    if missing:
        lines.append(f"  (no {' or '.join(missing)} in this run's ground truth)")
    return lines


def format_report(rep: dict[str, Any]) -> str:
    """A readable multi-line table of a report from :func:`compute_report`."""
    r = rep["run"]
    lines = [
        f"log       {r['path']}",
        f"run       strategy={r['strategy'] or '?'} task={r['task'] or '?'} seed={r['seed']} "
        f"drones={r['n_drones']} status={r['status']}",
        f"covered   {_fmt(r['covered_from_s'], 1)} – {_fmt(r['covered_to_s'], 1)} s "
        f"({r['n_instants']} sensing instants; configured {_fmt(r['configured_duration_s'], 0)} s)",
        f"params    R_f={r['footprint_radius_m']} m  V_n={r['speed_m_s']} m/s  "
        f"R_s={r['safety_radius_m']} m",
        "",
    ]
    c, pd = rep["cars"], rep["pedestrians"]
    # a kind that never appeared in the ground truth (e.g. no walkers simulated) gets no column
    kinds = [
        (name, part, w)
        for name, part, w in (("cars", c, 10), ("pedestrians", pd, 12))
        if part.get("mean_present")
    ]
    if kinds:
        lines += _window_lines(kinds, c, pd, float(r.get("window_s", 30.0)))
    else:
        lines.append(
            f"no cars or pedestrians in this log's ground truth (task {r['task'] or '?'}): "
            "no window efficiency or Q_heat"
        )
    a = rep.get("age") or {}
    if a:
        lines += [
            "",
            "information age (whole area)",
            f"  a_min {_fmt(a['a_min_s'], 1)} s   E_final {_fmt(a['E_final'])}   "
            f"E_mean {_fmt(a['E_mean'])} (after {_fmt(a['t_burn_s'], 0)} s)",
            f"  age / a_min at the end: mean {_fmt(a.get('mean_age_over_a_min'), 2)}   "
            f"95th percentile {_fmt(a['p95_age_over_a_min'], 2)}   "
            f"max {_fmt(a['max_age_over_a_min'], 2)}",
        ]
    for name, f in rep.get("fields", {}).items():
        lines.append(
            f"field {name:12s} RMSE {_fmt(f['rmse'])} {f['unit']} "
            f"(truth σ {_fmt(f['truth_std'])})  Pearson {_fmt(f['pearson'])}  "
            f"Spearman {_fmt(f['spearman'])}"
        )
    o = rep["operations"]
    lines += [
        "",
        "operations",
        f"  airborne {_fmt(o['airborne_fraction'])}  sensing {_fmt(o['sensing_fraction'])}"
        f"  battery swaps {o['battery_swaps']}  returning {_fmt(o['time_returning_s'], 0)} s"
        f"  queued {_fmt(o['time_queued_s'], 0)} s  lost {o['drones_lost']}",
        f"  min separation {_fmt(o['min_separation_m'], 2)} m  pair-instants < R_s "
        f"{o['violations']}, < 1 m {o['collisions']}  instants < 1 m {o['instants_under_1m']}"
        f"  time under R_s {_fmt(o['time_under_safety_s'], 1)} s",
    ]
    hl = rep.get("health") or {}
    if hl:
        spread = " ".join(_fmt(v, 0) for v in hl["drone_spread_m"])
        lines += [
            f"  road area observed {_fmt(hl['road_observed_fraction'])} (coverable "
            f"{_fmt(hl['coverable_fraction'])})  teleports {_fmt(hl['teleports'])}",
            f"  each drone's spread (RMS from its mean position), m: {spread}",
        ]
    if kinds:
        lines.append(f"  detections per drone (cars) {c['detections_per_drone']}")
    sr = rep.get("self_reported", {}).get("eta_cars")
    if sr and kinds:
        lines.append(
            f"  run's own /metrics η_cars: {sr['matched']}/{sr['windows']} windows "
            f"match, max |Δ| {_fmt(sr['max_abs_diff'], 4)}"
        )
    for w in rep.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)
