"""The notebook API: one object per log, with numpy arrays and the report.

Example::

    import analysis
    log = analysis.open_log("out/traffic.mcap")
    log.run.seed, log.run.strategy, log.scenario["swarm"]["motion"]["speed_m_s"]
    log.t_s                      # (n,) sensing instants, s
    log.drone_xy_m               # (n, N, 2) true drone positions, m
    log.cars.present_xy_m.row(i) # (k, 2) cars inside the area at instant i, m
    log.detections()             # dict of (K,) columns: t_s, drone, kind, object_id, x_m, y_m
    log.maps                     # "traffic/S2" -> GridSnapshot (values (nx, ny), geometry)
    rep = log.report()           # the dict of `swarmcity report --json`
    rep["cars"]["series"]        # η per window: start_s, eta
    frames = log.to_pandas()     # DataFrames of the tabular topics (needs pandas)

Everything comes from :func:`analysis.loader.load_log` (one pass over the file); the report is
:func:`analysis.report.compute_report` on the same arrays, so it equals ``report --json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from analysis.loader import load_log
from analysis.logdata import KindData, LogData
from bridge.log import topics as T
from swarmcity.grid import GridGeometry

__all__ = ["Log", "open_log"]


class Log:
    """One SwarmCity log, opened for analysis (see the module docstring).

    Attributes:
        path: the log file.
        data: the underlying :class:`analysis.loader.LogData` (every array the metrics use).
    """

    def __init__(self, data: LogData) -> None:
        self.path = Path(data.path)
        self.data = data
        self._reports: dict[tuple[float, bool], dict[str, Any]] = {}

    # --- metadata -----------------------------------------------------------------------------

    @property
    def run(self) -> T.RunInfo:
        """The run's metadata: seed, strategy, task, duration_s, epoch_s, software, ..."""
        return self.data.run

    @property
    def city(self) -> T.CityInfo:
        """The city's metadata: name, bbox_m, bases_m, grid, search_cell_m."""
        return self.data.city

    @property
    def scenario(self) -> Mapping[str, Any]:
        """The resolved scenario the run used (defaults filled in, overrides applied)."""
        return self.data.run.scenario

    @property
    def warnings(self) -> list[str]:
        """What the reader and the loader warned about (truncation, damaged chunks, ...)."""
        return list(self.data.warnings)

    # --- arrays -------------------------------------------------------------------------------

    @property
    def t_s(self) -> np.ndarray:
        """(n,) sensing instants, seconds."""
        return self.data.t_s

    @property
    def drone_ids(self) -> np.ndarray:
        """(N,) drone ids."""
        return self.data.drone_ids

    @property
    def drone_xy_m(self) -> np.ndarray:
        """(n, N, 2) true drone positions, metres (NaN where a drone is missing)."""
        return self.data.drone_xy_m

    @property
    def mode(self) -> np.ndarray:
        """(n, N) int modes (names in ``run.mode_names``; -1 = missing)."""
        return self.data.mode

    @property
    def sensing(self) -> np.ndarray:
        """(n, N) bool, sensing on."""
        return self.data.sensing

    @property
    def charge(self) -> np.ndarray:
        """(n, N) battery charge, fraction of a full battery."""
        return self.data.charge

    @property
    def cars(self) -> KindData:
        """Vehicles: ``names``, and per instant ``present`` / ``present_xy_m`` (truth inside the
        area) and ``detected`` / ``detected_xy_m`` / ``detected_drone`` (Ragged rows)."""
        return self.data.cars

    @property
    def pedestrians(self) -> KindData:
        """Walkers, as :attr:`cars`."""
        return self.data.pedestrians

    @property
    def maps(self) -> dict[str, T.GridSnapshot]:
        """Final maps of the swarm by "task/layer" (``/maps/final``): ``.values`` (nx, ny) and
        ``.geometry`` (origin_m, cell_m, shape)."""
        return dict(self.data.final_maps)

    @property
    def truth_fields(self) -> dict[str, list[T.GridSnapshot]]:
        """Environment truth fields by name (temperature, humidity, pollution), snapshots."""
        return {k: list(v) for k, v in self.data.truth_env.items()}

    @property
    def rasters(self) -> dict[str, np.ndarray]:
        """City rasters (road, ped, area, district, ...) on :attr:`raster_geometry`."""
        return dict(self.data.rasters)

    @property
    def raster_geometry(self) -> GridGeometry:
        """The fine grid of the rasters."""
        return self.data.geometry

    def detections(self, kind: str | None = None) -> dict[str, np.ndarray]:
        """Every detection as columns of equal length K: ``t_s``, ``drone`` (drone id),
        ``kind``, ``object_id``, ``x_m``, ``y_m`` (true object position). ``kind``: "car",
        "pedestrian" or None (both)."""
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("t_s", "drone", "kind", "object_id",
                                                             "x_m", "y_m")}  # fmt: skip
        for name, kd in (("car", self.data.cars), ("pedestrian", self.data.pedestrians)):
            if kind is not None and kind != name:
                continue
            rows = kd.detected.row_index()
            ids = self.data.drone_ids
            drone = np.where(kd.detected_drone.values >= 0, ids[kd.detected_drone.values], -1)
            cols["t_s"].append(self.data.t_s[rows])
            cols["drone"].append(drone)
            cols["kind"].append(np.full(len(rows), name, dtype=object))
            cols["object_id"].append(np.array(kd.names, dtype=object)[kd.detected.values])
            cols["x_m"].append(kd.detected_xy_m.values[:, 0])
            cols["y_m"].append(kd.detected_xy_m.values[:, 1])
        out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
        order = np.argsort(out["t_s"], kind="stable")
        return {k: v[order] for k, v in out.items()}

    def metrics(self) -> dict[str, np.ndarray]:
        """The run's own ``/metrics`` windows as columns: ``t_start_s`` and one per value."""
        ms = self.data.metrics
        keys = sorted({k for m in ms for k in m.values})
        out = {"t_start_s": np.array([m.t_start_s for m in ms], dtype=float)}
        for k in keys:
            out[k] = np.array([_num(m.values.get(k)) for m in ms], dtype=float)
        return out

    # --- report -------------------------------------------------------------------------------

    def report(self, window_s: float = 30.0, age: bool = True) -> dict[str, Any]:
        """The same dict as ``swarmcity report --json`` (with the time series); cached."""
        key = (float(window_s), bool(age))
        if key not in self._reports:
            from analysis.cli import _jsonable
            from analysis.report import compute_report

            self._reports[key] = _jsonable(compute_report(self.data, window_s=window_s, age=age))
        return self._reports[key]

    def to_pandas(self) -> dict[str, Any]:
        """DataFrames of the tabular data: ``states`` (one row per instant and drone),
        ``detections``, ``metrics``, ``events``, ``eta`` (η per window, both kinds) and ``age``
        (E(t)). Needs pandas (``pip install 'swarmcity[pandas]'``)."""
        try:
            import pandas as pd
        except ImportError:
            from swarmcity.errors import InputError

            raise InputError(
                "to_pandas() needs pandas: pip install 'swarmcity[pandas]' (or pandas)"
            ) from None
        d = self.data
        n, nd = d.mode.shape if d.mode.ndim == 2 else (0, 0)
        states = pd.DataFrame(
            {
                "t_s": np.repeat(d.t_s, nd),
                "drone": np.tile(d.drone_ids, n),
                "x_m": d.drone_xy_m[..., 0].ravel(),
                "y_m": d.drone_xy_m[..., 1].ravel(),
                "mode": [
                    d.run.mode_names[m] if 0 <= m < len(d.run.mode_names) else "?"
                    for m in d.mode.ravel()
                ],
                "sensing": d.sensing.ravel(),
                "charge": d.charge.ravel(),
            }
        )
        events = pd.DataFrame(
            [
                {"t_s": e.t_s, "kind": e.kind, "drone": e.drone, "data": dict(e.data)}
                for e in d.events
            ],
            columns=["t_s", "kind", "drone", "data"],
        )
        rep = self.report()
        eta = pd.DataFrame(
            {
                "start_s": rep["cars"]["series"]["start_s"],
                "eta_cars": rep["cars"]["series"]["eta"],
                "eta_pedestrians": rep["pedestrians"]["series"]["eta"],
            }
        )
        age = rep.get("age") or {}
        return {
            "states": states,
            "detections": pd.DataFrame(self.detections()),
            "metrics": pd.DataFrame(self.metrics()),
            "events": events,
            "eta": eta,
            "age": pd.DataFrame(age.get("series", {"t_s": [], "E": []})),
        }

    def __repr__(self) -> str:
        r = self.run
        return (
            f"<Log {self.path.name}: {r.task or '?'} {r.strategy or '?'} seed {r.seed}, "
            f"{self.data.n_drones} drones, {len(self.t_s)} instants to {self.data.t_end_s:.0f} s>"
        )


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def open_log(path: str | Path) -> Log:
    """Open a SwarmCity log for analysis (one pass over the file).

    Raises:
        InputError: the file does not exist.
        LogFormatError: the file is not a SwarmCity MCAP log.
    """
    return Log(load_log(path))
