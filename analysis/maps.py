"""The maps of ``swarmcity map``: one figure per kind, from what the log holds.

- ``traffic`` / ``pedestrians``: the truth density G beside the swarm's reconstruction R on the
  comparison cells (the maps Q_heat compares, :func:`analysis.report.heat_maps`).
- ``age``: the final information-age map (age of every flyable cell at the end, in units of
  a_min, :func:`analysis.report.age_series`) beside the swarm's own age pheromone map (the
  last ``/maps/final/environment/P`` or ``/maps/environment/P`` snapshot), when it was logged.
- ``temperature`` / ``humidity`` / ``pollution``: the truth field beside the field
  reconstructed from the drones' samples (:func:`analysis.report.field_maps`).

A kind the log cannot give (no truth of it, no samples) is an :class:`InputError` saying what
is missing and which kind fits the log.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from analysis import plots
from analysis.logdata import LogData
from analysis.report import FIELD_UNITS, age_series, field_maps, heat_maps
from bridge.log import topics as T
from bridge.log.geo import GeoFrame
from swarmcity.errors import InputError

__all__ = ["draw_map", "geo_frame", "pheromone_map"]


def _who(d: LogData) -> str:
    return f"{d.run.strategy or '?'}, seed {d.run.seed}"


def pheromone_map(d: LogData, log_path: str) -> T.GridSnapshot | None:
    """The swarm's last logged age pheromone map P (final map if logged, else the last
    periodic snapshot), or None."""
    snap = d.final_maps.get("environment/P")
    if snap is not None:
        return snap
    if "pheromone" not in d.cache:
        from bridge.log.reader import LogReader

        last = None
        with LogReader(log_path) as r:
            topic = T.topic_map("environment", "P")
            if r.topics().get(topic, 0):
                for rec in r.read(topic, start_s=d.t_s[-1] - 60.0 if len(d.t_s) else None):
                    last = rec
        d.cache["pheromone"] = last
    return d.cache["pheromone"]


def draw_map(
    d: LogData, kind: str, out: str | Path, log_name: str = "", *, lonlat: bool = False
) -> str:
    """Draw the ``kind`` map of the log ``d`` to ``out``; returns the figure's title.

    With ``lonlat``, the panels also get longitude/latitude ticks from the log's geographic
    projection (:func:`analysis.plots.add_geo_axes`); a log without one is an InputError.
    """
    frame = geo_frame(d, log_name) if lonlat else None
    fig, title = _figure(d, kind, log_name)
    if frame is not None:
        plots.add_geo_axes(fig, frame.lonlat)
    plots.save(fig, out)
    return title


def geo_frame(d: LogData, log_name: str = "") -> GeoFrame:
    """The log's projection (world metres -> WGS84), from its ``city`` metadata."""
    frame = GeoFrame.from_mapping(d.city.geo)
    if frame is None:
        raise InputError(
            f"{log_name or d.path}: this log has no geographic projection (its network has "
            "none and the scenario set no [city] origin_lat_lon, or the log predates them); "
            "drop --lonlat"
        )
    return frame


def _figure(d: LogData, kind: str, log_name: str) -> tuple[Figure, str]:
    """The figure of the ``kind`` map, unsaved, and its title."""
    road = d.mask("road")
    if kind in ("traffic", "pedestrians"):
        k = d.cars if kind == "traffic" else d.pedestrians
        if not len(k.present.values):
            raise InputError(
                f"{log_name or d.path}: no {'vehicles' if kind == 'traffic' else 'pedestrians'} "
                f"in this log's ground truth (task {d.run.task or '?'}); try --kind age"
            )
        grid = d.grid()
        g, r, comp, _area, _src = heat_maps(d, k, kind, "road" if kind == "traffic" else "ped")
        from analysis.heatmap import heat_score

        q = heat_score(r, g, comp)
        obj = "vehicles" if kind == "traffic" else "pedestrians"
        title = f"{kind}: truth vs swarm map (Q_heat = {q.q:.2f}, {q.n_cells} cells) — {_who(d)}"
        fig = plots.plot_maps_side_by_side(
            np.where(comp, g, np.nan),
            np.where(comp, r, np.nan),
            grid.coarse,
            None,
            road=road,
            road_geometry=d.geometry,
            title=title,
            unit=f"{obj} / m² of mask (time mean)",
            measured_unit="S2 sources / m² of mask",
            same_scale=False,
            cmap="YlOrRd",
        )
        return fig, title
    if kind == "age":
        s = age_series(d)
        if s is None or s.final_age_s is None:
            raise InputError(f"{log_name or d.path}: no drone states to compute ages from")
        grid = d.grid()
        ages = np.where(grid.flyable, s.final_age_s / s.a_min_s, np.nan)
        title = (
            f"information age at t = {d.t_end_s:.0f} s (E_final = {s.e_final():.2f}, "
            f"a_min = {s.a_min_s:.0f} s) — {_who(d)}"
        )
        ph = pheromone_map(d, log_name or d.path)
        if ph is None:
            fig = plots.plot_map(
                ages,
                grid.fine,
                None,
                road=road if road.any() else None,
                road_geometry=d.geometry,
                title=title,
                unit="age / a_min",
                cmap="magma",
            )
        else:
            fig = plots.plot_maps_side_by_side(
                ages,
                np.asarray(ph.values, dtype=float),
                grid.fine,
                None,
                measured_geometry=ph.geometry,
                road=road if road.any() else None,
                road_geometry=d.geometry,
                title=title,
                unit="age / a_min (from the log's truth)",
                truth_title="information age, computed from the drones' true tracks",
                measured_title=f"the swarm's own age pheromone P at t = {ph.t_s:.0f} s",
                measured_unit="P (pheromone units)",
                same_scale=False,
                cmap="magma",
            )
        return fig, title
    if kind in FIELD_UNITS:
        fm = field_maps(d, kind)
        if fm is None:
            raise InputError(
                f"{log_name or d.path}: no {kind} truth field or samples in this log (fields "
                f"are logged by environment runs); try --kind age"
            )
        truth, est, sc = fm
        unit = FIELD_UNITS[kind]
        title = (
            f"{kind}: truth at {truth.t_s:.0f} s vs interpolated samples "
            f"(RMSE {sc.rmse:.2f} {unit}, Pearson {sc.pearson:.2f})"
        )
        fig = plots.plot_maps_side_by_side(
            np.asarray(truth.values, float),
            est,
            truth.geometry,
            None,
            road=road,
            road_geometry=d.geometry,
            title=title,
            unit=unit,
            measured_title="reconstructed from drone samples",
        )
        return fig, title
    raise InputError(f"--kind {kind!r}: not a map kind")
