"""Figures of SwarmCity runs (matplotlib, Agg; no window, no global pyplot state).

Every function takes plain arrays, draws one readable figure (title, axis units, colour bar, the
city's road mask underneath maps) and saves it to ``out`` (PNG, SVG, PDF, ... by suffix; see
:func:`check_output`). A figure is written to a temporary file beside ``out`` and renamed, so an
existing file is never half-overwritten. Each also returns the
:class:`matplotlib.figure.Figure` for tests or further editing.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.ticker import ScalarFormatter
from numpy.typing import NDArray

from swarmcity.files import replace_when_done
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
#: World metres (n, 2) -> (lon, lat) in degrees, each (n,) (:meth:`bridge.log.geo.GeoFrame.lonlat`).
LonLat = Callable[[FloatArray], tuple[FloatArray, FloatArray]]

_MAP_X_LABEL = "x east (m)"

__all__ = [
    "add_geo_axes",
    "check_output",
    "image_formats",
    "plot_comparison",
    "plot_efficiency",
    "plot_map",
    "plot_maps_side_by_side",
    "plot_tracks",
    "save",
]

_ROAD_CMAP = ListedColormap([(1, 1, 1, 0), (0.55, 0.55, 0.55, 1.0)])


def _new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def image_formats() -> list[str]:
    """File suffixes matplotlib can write (png, svg, pdf, ...)."""
    return sorted(FigureCanvasAgg.get_supported_filetypes())


def check_output(out: str | Path, flag: str = "--out") -> Path:
    """Check, before any work, that a figure can be written to ``out``.

    The suffix must be an image format (:func:`image_formats`), ``out`` must not be a directory,
    and its directory must exist (or be creatable) and be writable.

    Raises:
        InputError: naming ``flag``, the value and what is expected.
    """
    from swarmcity.errors import InputError

    p = Path(out)
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in image_formats():
        raise InputError(
            f"{flag} {p}: unknown image format {p.suffix or '(no suffix)'!r}; use one of "
            f"{', '.join('.' + f for f in image_formats())}"
        )
    if p.is_dir():
        raise InputError(f"{flag} {p}: is a directory; give an image file name")
    parent = p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{flag} {p}: cannot write there ({exc.strerror or exc})") from None
    return p


def save(fig: Figure, out: str | Path | None) -> Figure:
    if out is not None:
        p = Path(out)
        p.parent.mkdir(parents=True, exist_ok=True)
        fmt = p.suffix.lower().lstrip(".") or "png"
        with replace_when_done(p) as fh:
            fig.savefig(fh, format=fmt)
    return fig


def _draw_city(ax: Axes, road: BoolArray | None, geometry: GridGeometry | None) -> None:
    """Draw the road mask (grey on white) under a map, in metres."""
    if road is None or geometry is None:
        return
    ax.imshow(
        np.asarray(road, dtype=float).T,
        origin="lower",
        extent=geometry.extent_m,
        cmap=_ROAD_CMAP,
        vmin=0,
        vmax=1,
        interpolation="nearest",
        zorder=0,
    )


def _map_axes(ax: Axes, geometry: GridGeometry, title: str) -> None:
    x0, x1, y0, y1 = geometry.extent_m
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel(_MAP_X_LABEL)
    ax.set_ylabel("y north (m)")
    ax.set_title(title)


def _smooth_pair(
    u: FloatArray, v: FloatArray
) -> tuple[Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]]:
    """u -> v and v -> u as cubic fits of the samples (smooth, and extrapolating beyond the
    panel's edge, where matplotlib places the ticks it then drops)."""
    from numpy.polynomial import Polynomial

    fwd, inv = Polynomial.fit(u, v, 3), Polynomial.fit(v, u, 3)
    return (lambda x: fwd(np.asarray(x, float))), (lambda y: inv(np.asarray(y, float)))


def add_geo_axes(fig: Figure, lonlat: LonLat) -> Figure:
    """Longitude ticks on top and latitude ticks on the right of every map panel of ``fig``.

    Basemap-free: the degrees are those of the projection along the panel's centre lines
    (longitude along the horizontal one, latitude along the vertical one); over a city the
    meridians' convergence moves a tick by far less than its spacing. ``lonlat`` maps world
    metres (n, 2) to degrees.
    """
    for ax in fig.axes:
        if ax.get_xlabel() != _MAP_X_LABEL:
            continue
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        xs, ys = np.linspace(x0, x1, 65), np.linspace(y0, y1, 65)
        lon, _ = lonlat(np.column_stack([xs, np.full_like(xs, 0.5 * (y0 + y1))]))
        _, lat = lonlat(np.column_stack([np.full_like(ys, 0.5 * (x0 + x1)), ys]))
        top = ax.secondary_xaxis("top", functions=_smooth_pair(xs, lon))
        right = ax.secondary_yaxis("right", functions=_smooth_pair(ys, lat))
        top.set_xlabel("longitude (° E)")
        right.set_ylabel("latitude (° N)")
        for axis in (top.xaxis, right.yaxis):
            axis.set_major_formatter(ScalarFormatter(useOffset=False))
        top.tick_params(axis="x", labelrotation=30, labelsize=7)
        right.tick_params(axis="y", labelsize=7)
    return fig


def plot_efficiency(
    runs: Sequence[tuple[FloatArray, FloatArray]],
    out: str | Path | None = None,
    *,
    title: str = "Window efficiency over time",
    ylabel: str = "efficiency η (observed / present)",
    reference: Mapping[str, float] | None = None,
    n_points: int = 400,
) -> Figure:
    """Efficiency over time of several runs: mean line and min–max band.

    Args:
        runs: one (t_s (n,), values (n,)) per log.
        reference: horizontal reference lines, label -> value (e.g. the source's 0.28).
    """
    fig = _new_figure(8, 4.5)
    ax = fig.add_subplot()
    runs = [(np.asarray(t, float), np.asarray(v, float)) for t, v in runs if len(t)]
    if runs:
        t_lo = max(r[0][0] for r in runs)
        t_hi = min(r[0][-1] for r in runs)
        if t_hi <= t_lo:
            t_hi = max(r[0][-1] for r in runs)
        tt = np.linspace(t_lo, t_hi, n_points)
        ys = np.array([np.interp(tt, t, np.where(np.isfinite(v), v, np.nan)) for t, v in runs])
        if len(runs) > 1:
            ax.fill_between(
                tt / 60, np.nanmin(ys, 0), np.nanmax(ys, 0), alpha=0.25, label="min–max"
            )
            for t, v in runs:
                ax.plot(t / 60, v, lw=0.5, alpha=0.35, color="grey")
        ax.plot(tt / 60, np.nanmean(ys, 0), lw=2, label=f"mean of {len(runs)} run(s)")
    for label, val in (reference or {}).items():
        ax.axhline(val, ls="--", lw=1, color="k")
        ax.annotate(label, (0.01, val), xycoords=("axes fraction", "data"), va="bottom")
    ax.set_xlabel("simulated time (min)")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="lower right")
    return save(fig, out)


def plot_map(
    values: FloatArray,
    geometry: GridGeometry,
    out: str | Path | None = None,
    *,
    road: BoolArray | None = None,
    road_geometry: GridGeometry | None = None,
    title: str = "Traffic density",
    unit: str = "vehicles / m² of road",
    cmap: str = "inferno",
    log: bool = False,
) -> Figure:
    """One (nx, ny) map over the city, zeros/NaN transparent, road mask underneath."""
    fig = _new_figure(7, 6)
    ax = fig.add_subplot()
    _map_panel(fig, ax, values, geometry, road, road_geometry, title, unit, cmap, log, None)
    return save(fig, out)


def _map_panel(
    fig: Figure,
    ax: Axes,
    values: FloatArray,
    geometry: GridGeometry,
    road: BoolArray | None,
    road_geometry: GridGeometry | None,
    title: str,
    unit: str,
    cmap: str,
    log: bool,
    vrange: tuple[float, float] | None,
) -> None:
    from matplotlib.colors import LogNorm, Normalize

    v = np.asarray(values, dtype=float)
    shown = np.where(np.isfinite(v) & ((v > 0) if log else True), v, np.nan)
    finite = shown[np.isfinite(shown)]
    lo, hi = (
        vrange
        if vrange is not None
        else ((float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    )
    if log:
        lo = max(lo, hi * 1e-3) if hi > 0 else 1e-6
        norm = LogNorm(lo, max(hi, lo * 10))
    else:
        norm = Normalize(lo, hi if hi > lo else lo + 1)
    _draw_city(ax, road, road_geometry or geometry)
    im = ax.imshow(
        np.ma.masked_invalid(shown).T,
        origin="lower",
        extent=geometry.extent_m,
        cmap=cmap,
        norm=norm,
        interpolation="nearest",
        alpha=0.9,
        zorder=1,
    )
    _map_axes(ax, geometry, title)
    fig.colorbar(im, ax=ax, label=unit, shrink=0.85)


def plot_maps_side_by_side(
    truth: FloatArray,
    measured: FloatArray,
    geometry: GridGeometry,
    out: str | Path | None = None,
    *,
    measured_geometry: GridGeometry | None = None,
    road: BoolArray | None = None,
    road_geometry: GridGeometry | None = None,
    title: str = "",
    unit: str = "",
    truth_title: str = "ground truth",
    measured_title: str = "measured by the swarm",
    cmap: str = "viridis",
    same_scale: bool = True,
    measured_unit: str | None = None,
) -> Figure:
    """Truth and measured maps side by side (same colour scale unless ``same_scale=False``)."""
    fig = _new_figure(13, 5.8)
    axs = fig.subplots(1, 2)
    vr = None
    if same_scale:
        both = np.concatenate([np.ravel(truth), np.ravel(measured)]).astype(float)
        both = both[np.isfinite(both)]
        vr = (float(both.min()), float(both.max())) if both.size else None
    _map_panel(
        fig, axs[0], truth, geometry, road, road_geometry, truth_title, unit, cmap, False, vr
    )
    _map_panel(
        fig,
        axs[1],
        measured,
        measured_geometry or geometry,
        road,
        road_geometry,
        measured_title,
        measured_unit or unit,
        cmap,
        False,
        vr,
    )
    if title:
        fig.suptitle(title)
    return save(fig, out)


def plot_tracks(
    t_s: FloatArray,
    xy_m: FloatArray,
    geometry: GridGeometry,
    out: str | Path | None = None,
    *,
    swaps: Sequence[tuple[float, int]] = (),
    bases_m: FloatArray | None = None,
    road: BoolArray | None = None,
    title: str = "Drone tracks",
    drone_ids: Sequence[int] | None = None,
) -> Figure:
    """Per-drone tracks over the city with battery exchanges marked.

    Args:
        t_s: (n,) times, seconds.
        xy_m: (n, N, 2) true positions, metres.
        swaps: (t_s, drone index) of each battery exchange.
        bases_m: (B, 2) charging bases, metres.
    """
    fig = _new_figure(7.5, 6.5)
    ax = fig.add_subplot()
    _draw_city(ax, road, geometry)
    xy = np.asarray(xy_m, dtype=float)
    n_drones = xy.shape[1] if xy.ndim == 3 else 0
    ids = list(drone_ids) if drone_ids is not None else list(range(n_drones))
    cmap = __import__("matplotlib").colormaps["tab10"]
    for d in range(n_drones):
        ax.plot(xy[:, d, 0], xy[:, d, 1], lw=0.6, color=cmap(d % 10), label=f"drone {ids[d]}")
    t = np.asarray(t_s, dtype=float)
    for k, (ts, d) in enumerate(swaps):
        i = int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))
        ax.plot(
            *xy[i, d],
            marker="X",
            ms=9,
            color=cmap(d % 10),
            mec="k",
            label="battery exchange" if k == 0 else None,
            zorder=3,
        )
    if bases_m is not None and len(bases_m):
        b = np.asarray(bases_m, dtype=float).reshape(-1, 2)
        ax.plot(b[:, 0], b[:, 1], "s", ms=10, color="cyan", mec="k", label="base", zorder=3)
    _map_axes(ax, geometry, f"{title} ({t[0] / 60:.0f}–{t[-1] / 60:.0f} min)" if len(t) else title)
    ax.legend(loc="upper right", fontsize=7, ncols=2, framealpha=0.8)
    return save(fig, out)


def plot_comparison(
    groups: Mapping[str, Sequence[float]],
    out: str | Path | None = None,
    *,
    metric: str = "η_final",
    title: str = "",
    ci: Mapping[str, tuple[float, float]] | None = None,
) -> Figure:
    """Per-group mean with 95 % t-interval error bars and the individual runs as dots.

    Each group's label says its n; a group with one run (or no finite value) says that its
    interval cannot be computed instead of drawing a zero-width bar.
    """
    fig = _new_figure(max(5, 1.2 * len(groups) + 2), 4.5)
    ax = fig.add_subplot()
    labels = list(groups)
    ticks = []
    for i, g in enumerate(labels):
        vals = np.asarray(groups[g], dtype=float)
        vals = vals[np.isfinite(vals)]
        ticks.append(f"{g}\nn = {len(vals)}")
        if not len(vals):
            ax.annotate("no value", (i, 0), ha="center", va="bottom", fontsize=8, color="0.4")
            continue
        m = vals.mean()
        lo, hi = (ci or {}).get(g, (m, m))
        ax.bar(i, m, color="C0", alpha=0.6)
        if len(vals) > 1 and np.isfinite(lo) and np.isfinite(hi):
            ax.errorbar(i, m, yerr=[[m - lo], [hi - m]], color="k", capsize=6)
        else:
            ax.annotate(
                "n = 1: no interval",
                (i, m),
                xytext=(0, 4),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=8,
                color="0.3",
            )
        ax.plot(
            np.full(len(vals), i) + np.linspace(-0.15, 0.15, len(vals)), vals, "o", color="C1", ms=4
        )
    ax.set_xticks(range(len(labels)), ticks)
    ax.set_ylabel(metric)
    ax.set_title(title or f"{metric}: mean and 95 % t-interval")
    ax.grid(axis="y", alpha=0.3)
    return save(fig, out)
