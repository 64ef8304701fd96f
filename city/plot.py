"""Map of a built city (matplotlib, Agg backend): districts, roads, sidewalks, bases, scale bar."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

_COLOURS = {
    "centre": "#f4c7a1", "residential_north": "#fff2b3", "residential_south": "#fff2b3",
    "industrial": "#c9c3d9", "park": "#b8e0a8", "station": "#d5e8f5", "airport": "#e0e0e0",
    "stadium": "#f5d0dc", "city": "#f2f2f2",
}  # fmt: skip


def plot_city(city: Any, out: Path, dpi: int = 150) -> Path:
    """Draw ``city`` (a :class:`city.model.City`) to the PNG ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    r = city.rasters
    w, h = city.bbox_m
    fig, ax = plt.subplots(figsize=(8, 8))
    for name, poly in city.districts.items():
        ax.add_patch(Polygon(poly, closed=True, fc=_COLOURS.get(name, "#eeeeee"), ec="0.5",
                             lw=0.8, zorder=0))  # fmt: skip
        cx, cy = poly.mean(axis=0)
        ax.text(cx, cy, name.replace("_", "\n"), ha="center", va="center", fontsize=7,
                color="0.3", zorder=5)  # fmt: skip
    for poly in city.buildings.values():
        ax.add_patch(Polygon(poly, closed=True, fc="#8c8c8c", ec="none", zorder=1, alpha=0.6))
    rgba = np.zeros((*r.geometry.shape, 4))
    rgba[r.ped.data] = (0.35, 0.55, 0.95, 0.9)
    rgba[r.road.data] = (0.15, 0.15, 0.15, 1.0)
    ax.imshow(np.transpose(rgba, (1, 0, 2)), origin="lower", extent=r.geometry.extent_m,
              interpolation="nearest", zorder=2)  # fmt: skip
    b = city.bases_m
    ax.scatter(b[:, 0], b[:, 1], marker="^", s=90, c="#e8301c", ec="k", zorder=6, label="bases")
    bar = 100.0 if w >= 400 else 50.0
    x0, y0 = 0.05 * w, 0.03 * h
    ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=3, zorder=7)
    ax.text(x0 + bar / 2, y0 + 0.012 * h, f"{bar:.0f} m", ha="center", fontsize=8, zorder=7)
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x east, m")
    ax.set_ylabel("y north, m")
    ax.set_title("SwarmCity: roads (black), pedestrian ways (blue), bases (red)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
