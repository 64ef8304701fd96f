"""A custom plot from a log, notebook style (run it as a script or cell by cell).

    python docs/examples/notebook.py out/traffic.mcap out/eta-and-drones.png

It opens the log with the notebook API, prints a few metrics, and draws a figure the CLI does not
make: the window efficiency η over time beside where each drone spent its time.
"""

from __future__ import annotations

import sys

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import analysis

log_path = sys.argv[1] if len(sys.argv) > 1 else "out/traffic.mcap"
out_path = sys.argv[2] if len(sys.argv) > 2 else "eta-and-drones.png"

# %% open the log: metadata, the resolved scenario, arrays
log = analysis.open_log(log_path)
print(log)
print("speed:", log.scenario["swarm"]["motion"]["speed_m_s"], "m/s; drones:", len(log.drone_ids))

# %% the report: the same dict as `swarmcity report --json`, with its time series
rep = log.report()
kind = "pedestrians" if log.run.task == "pedestrians" else "cars"
series = rep[kind]["series"]
print(f"η_final ({kind}) = {rep[kind]['eta_final']}, E_final = {rep['age'].get('E_final')}")

# %% a custom figure: η per window, and the drones' visits per 20 m cell
fig = Figure(figsize=(11, 4.5), layout="constrained")
FigureCanvasAgg(fig)
ax1, ax2 = fig.subplots(1, 2)
t_min = np.asarray(series["start_s"]) / 60
eta = np.array([np.nan if v is None else v for v in series["eta"]])
ax1.plot(t_min, eta, lw=1)
ax1.set(xlabel="simulated time (min)", ylabel=f"η ({kind}, 30 s windows)", ylim=(0, 1))
if not np.isfinite(eta).any():  # a plain-area log has no objects: plot E(t) instead
    age = rep["age"]["series"]
    ax1.plot(np.asarray(age["t_s"]) / 60, age["E"], lw=1)
    ax1.set(ylabel="E(t) = a_min / mean age")
xy = log.drone_xy_m[log.sensing]  # (k, 2) positions of the sensing drones, m
x0, x1, y0, y1 = log.raster_geometry.extent_m
h = ax2.hist2d(xy[:, 0], xy[:, 1], bins=[np.arange(x0, x1 + 20, 20), np.arange(y0, y1 + 20, 20)],
               cmap="viridis", cmin=1)  # fmt: skip
fig.colorbar(h[3], ax=ax2, label="drone-instants per 20 m cell")
ax2.set(aspect="equal", xlabel="x east (m)", ylabel="y north (m)", title="where the drones sensed")
fig.suptitle(f"{log.run.task}, {log.run.strategy}, seed {log.run.seed}")
fig.savefig(out_path)
print("wrote", out_path)

# %% DataFrames (pip install 'swarmcity[pandas]')
try:
    frames = log.to_pandas()
    print(frames["states"].groupby("mode").size())
except Exception as exc:  # pandas missing
    print("to_pandas:", exc)
