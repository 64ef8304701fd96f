"""Map of a built city (matplotlib, Agg backend): districts, roads, sidewalks, bases, scale bar."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swarmcity.files import replace_when_done

_COLOURS = {
    "centre": "#f4c7a1", "residential_north": "#fff2b3", "residential_south": "#fff2b3",
    "industrial": "#c9c3d9", "park": "#b8e0a8", "station": "#d5e8f5", "airport": "#e0e0e0",
    "stadium": "#f5d0dc", "city": "#f2f2f2",
}  # fmt: skip


def network_name(city: Any) -> str:
    """The name to show for a city: "SwarmCity" for the built-in layout, else the stem of the
    user's network file (``my.net.xml.gz`` -> ``my``)."""
    net = getattr(getattr(city.settings, "city", None), "net", None)
    if not net:
        return "SwarmCity"
    name = Path(str(net)).name
    for ext in (".gz", ".xml", ".net"):
        name = name.removesuffix(ext)
    return name or str(net)


def content_extent(city: Any, margin: float = 0.03) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of what there is to draw (roads, sidewalks, bases), metres, with a
    margin of ``margin`` of the larger side; the whole box if the rasters are empty."""
    r = city.rasters
    w, h = city.bbox_m
    streets = np.asarray(r.road.data, bool) | np.asarray(r.ped.data, bool)
    if not streets.any():
        return 0.0, float(w), 0.0, float(h)
    ii, jj = np.nonzero(streets)
    g = r.geometry
    ox, oy = g.origin_m
    x0, x1 = ox + ii.min() * g.cell_m, ox + (ii.max() + 1) * g.cell_m
    y0, y1 = oy + jj.min() * g.cell_m, oy + (jj.max() + 1) * g.cell_m
    b = np.asarray(city.bases_m, dtype=float).reshape(-1, 2)
    if len(b):
        x0, x1 = min(x0, b[:, 0].min()), max(x1, b[:, 0].max())
        y0, y1 = min(y0, b[:, 1].min()), max(y1, b[:, 1].max())
    pad = margin * max(x1 - x0, y1 - y0)
    return x0 - pad, x1 + pad, y0 - pad, y1 + pad


def plot_city(city: Any, out: Path, dpi: int = 150) -> Path:
    """Draw ``city`` (a :class:`city.model.City`) to the PNG ``out``; returns ``out``.

    The frame is fitted to the network's extent (the figure takes its aspect ratio), the title
    names the network, and district labels sit on a light box above the roads. The image is
    written beside ``out`` and renamed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    r = city.rasters
    x0, x1, y0, y1 = content_extent(city)
    w, h = x1 - x0, y1 - y0
    aspect = h / w if w > 0 else 1.0
    fw = 9.0 if aspect <= 1 else max(4.5, 9.0 / aspect)
    fig, ax = plt.subplots(figsize=(fw, min(12.0, max(3.5, fw * aspect + 1.0))))
    label_box = {"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.6", "alpha": 0.85}
    for name, poly in city.districts.items():
        ax.add_patch(Polygon(poly, closed=True, fc=_COLOURS.get(name, "#eeeeee"), ec="0.5",
                             lw=0.8, zorder=0))  # fmt: skip
        if len(city.districts) > 1:
            cx, cy = poly.mean(axis=0)
            ax.text(cx, cy, name.replace("_", " "), ha="center", va="center", fontsize=8,
                    color="0.15", zorder=8, bbox=label_box)  # fmt: skip
    for poly in city.buildings.values():
        ax.add_patch(Polygon(poly, closed=True, fc="#8c8c8c", ec="none", zorder=1, alpha=0.6))
    rgba = np.zeros((*r.geometry.shape, 4))
    rgba[r.ped.data] = (0.35, 0.55, 0.95, 0.9)
    rgba[r.road.data] = (0.15, 0.15, 0.15, 1.0)
    ax.imshow(np.transpose(rgba, (1, 0, 2)), origin="lower", extent=r.geometry.extent_m,
              interpolation="nearest", zorder=2)  # fmt: skip
    b = city.bases_m
    ax.scatter(b[:, 0], b[:, 1], marker="^", s=90, c="#e8301c", ec="k", zorder=6, label="bases")
    bar = float(10 ** np.floor(np.log10(max(w, 1.0) / 4)))
    bx, by = x0 + 0.05 * w, y0 + 0.03 * h
    ax.plot([bx, bx + bar], [by, by], color="k", lw=3, zorder=9)
    ax.text(bx + bar / 2, by + 0.012 * h, f"{bar:.0f} m", ha="center", fontsize=8, zorder=9,
            bbox={**label_box, "ec": "none"})  # fmt: skip
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x east, m")
    ax.set_ylabel("y north, m")
    ax.set_title(f"{network_name(city)}: roads (black), pedestrian ways (blue), bases (red)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    try:
        with replace_when_done(out) as fh:
            fig.savefig(fh, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return out
