"""Environment truth fields: temperature (°C), relative humidity (%) and NOx (µg/m³).

Numpy, with a numba kernel for the point lookups. Static land-use fractions (centre,
industrial, park, road cover) are smoothed on the fine grid once; the fields combine them
with the scenario clock:

* temperature = seasonal mean (coldest mid-January) + diurnal cycle (max 15:00) + land-use
  offsets (centre warmer, park cooler, industry and road cover warmer);
* humidity = mean + seasonal term - ``humidity_per_k`` x local warming + park moisture;
* NOx = background x traffic profile + industrial estate x working-hours profile + centre +
  cars: per-vehicle emissions (mg/s) deposited on an 8 m grid, mixed into ``mixing_height_m``,
  decaying with ``car_decay_s`` and smoothed (call :meth:`Environment.add_emissions` each tick).

Every field is evaluable at points ``(x_m, y_m)`` of any equal shape at time ``t_s`` and as a
grid ``(nx, ny)`` on the fine geometry. The car part is the state after the latest
``add_emissions``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from city.config import EnvironmentConfig
from city.demand import Clock, _bump
from swarmcity.grid import GridGeometry

FloatArray = NDArray[np.float64]


def box_blur(a: FloatArray, r: int, passes: int = 3) -> FloatArray:
    """Approximate Gaussian blur (std ~ r * sqrt(passes/3)) of a 2-D array by box passes.

    Edges are handled by renormalising with the blurred ones-mask (no darkening at borders).
    The passes run in :func:`_box_passes_nb` (running sums over the zero-padded lines).
    """
    if r <= 0:
        return a.astype(np.float64, copy=True)
    num = _box_passes_nb(np.ascontiguousarray(a, dtype=np.float64), r, passes)
    return num / _blur_norm(num.shape, r, passes)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _box_line_nb(line: FloatArray, r: int, cs: FloatArray) -> None:
    """One box sum of half-width ``r`` along a 1-D ``line`` (a row or a column), in place.

    The running sum over the line padded with r + 1 zeros before and r after, then
    differences 2r + 1 apart: the additions of ``np.cumsum`` over the padded line, in its
    order. ``cs`` (>= len + 2r + 1) is scratch whose first r + 1 entries are 0.
    """
    n = line.shape[0]
    c = 0.0
    for m in range(n):
        c = c + line[m]
        cs[r + 1 + m] = c
    for k in range(n + r + 1, n + 2 * r + 1):
        c = c + 0.0
        cs[k] = c
    for k in range(n):
        line[k] = cs[k + 2 * r + 1] - cs[k]


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _box_passes_nb(a: FloatArray, r: int, passes: int) -> FloatArray:
    """``passes`` box sums of half-width ``r`` cells along axis 0 then axis 1 of (nx, ny) ``a``
    (:func:`_box_line_nb` per column, then per row), equal to the numpy passes bit for bit.
    Returns a new array."""
    nx, ny = a.shape
    x = a.copy()
    cs = np.zeros(max(nx, ny) + 2 * r + 1)
    for _ in range(passes):
        for j in range(ny):
            _box_line_nb(x[:, j], r, cs)
        for i in range(nx):
            _box_line_nb(x[i], r, cs)
    return x


def _blur_norm(shape: tuple[int, ...], r: int, passes: int) -> FloatArray:
    """The blurred ones-mask of :func:`box_blur` for ``shape`` (computed once per shape)."""
    key = (tuple(shape), r, passes)
    den = _BLUR_NORM.get(key)
    if den is None:
        den = _box_passes_nb(np.ones(shape), r, passes)
        den.flags.writeable = False
        _BLUR_NORM[key] = den
    return den


#: Blurred ones-masks of :func:`box_blur` by (shape, r, passes) (same values on every call).
_BLUR_NORM: dict[tuple[tuple[int, ...], int, int], FloatArray] = {}


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _bilinear_nb(
    stack: FloatArray,
    ox: float,
    oy: float,
    cell: float,
    x_m: FloatArray,
    y_m: FloatArray,
    out: FloatArray,
) -> None:
    """Bilinear lookups of a (nx, ny, F) stack at P points (x_m, y_m (P,), metres) into ``out``
    (P, F), clamped to the cell centres; ``(ox, oy)`` origin, ``cell`` cell side, metres.

    Point for point the floating-point operations of the former numpy expression, in the same
    order (index, clip, floor, weights, four corner products summed left to right), so the
    results are bit-identical; one call instead of ~30 small numpy operations.
    """
    nx, ny, nf = stack.shape
    for n in range(x_m.shape[0]):
        fx = min(max((x_m[n] - ox) / cell - 0.5, 0.0), nx - 1.0)
        fy = min(max((y_m[n] - oy) / cell - 0.5, 0.0), ny - 1.0)
        i0 = min(math.floor(fx), nx - 2) if nx > 1 else 0
        j0 = min(math.floor(fy), ny - 2) if ny > 1 else 0
        tx = fx - i0
        ty = fy - j0
        i1 = min(i0 + 1, nx - 1)
        j1 = min(j0 + 1, ny - 1)
        for f in range(nf):
            out[n, f] = (
                stack[i0, j0, f] * (1 - tx) * (1 - ty)
                + stack[i1, j0, f] * tx * (1 - ty)
                + stack[i0, j1, f] * (1 - tx) * ty
                + stack[i1, j1, f] * tx * ty
            )


def bilinear(
    field_: FloatArray, geom: GridGeometry, x_m: FloatArray, y_m: FloatArray
) -> FloatArray:
    """Bilinear interpolation of a cell-centred (nx, ny) field at points (any shape), clamped."""
    f = np.asarray(field_, dtype=np.float64)
    v = _bilinear_stack(f[:, :, None], geom, x_m, y_m)[..., 0]
    return v[()] if v.ndim == 0 else v


def _bilinear_stack(
    stack: FloatArray, geom: GridGeometry, x_m: FloatArray, y_m: FloatArray
) -> FloatArray:
    """:func:`bilinear` of every field of a (nx, ny, F) stack at once: (..., F), the same
    floating-point operations per field (one index computation per point, :func:`_bilinear_nb`).
    """
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    x, y = np.broadcast_arrays(x, y)
    st = np.asarray(stack, dtype=np.float64)
    out = np.empty((x.size, st.shape[2]))
    ox, oy = geom.origin_m[0], geom.origin_m[1]
    _bilinear_nb(st, float(ox), float(oy), float(geom.cell_m), x.ravel(), y.ravel(), out)
    return out.reshape(*x.shape, st.shape[2])


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _point_fields_nb(lu: FloatArray, car: FloatArray, k: FloatArray, out: FloatArray) -> None:
    """Temperature (°C), humidity (%) and NOx (µg/m³) at P points into ``out`` (3, P).

    ``lu`` (P, 4) land-use fractions, ``car`` (P,) car NOx, ``k`` the constants of
    :meth:`Environment.sample` (config factors and time parts, products of scalars formed as
    in the numpy expressions). Point by point the operations of :meth:`Environment._warming_k`,
    :meth:`Environment._humidity` (clip NaN-preserving, like ``np.clip``) and
    :meth:`Environment._static_nox` in their order, so the values are bit-identical.
    """
    for n in range(lu.shape[0]):
        c, i, p, r = lu[n, 0], lu[n, 1], lu[n, 2], lu[n, 3]
        w = k[0] * c + k[1] * i + k[2] * p + k[3] * r
        out[0, n] = k[4] + w
        rh = k[6] - k[7] * (k[5] + w) + k[8] * p
        if rh < 2.0:
            rh = 2.0
        elif rh > 100.0:
            rh = 100.0
        out[1, n] = rh
        out[2, n] = k[9] + k[10] * i + k[11] * c + car[n]


@dataclass(frozen=True)
class _TimeParts:
    """Scalar parts of the fields at one time ``t_s`` (see :meth:`Environment._time_parts`)."""

    t_s: float
    season_c: float  # seasonal mean temperature, °C
    diurnal_k: float  # diurnal temperature swing, K
    seasonal_rh_pct: float  # seasonal humidity term, %
    traffic: float  # traffic factor of the NOx background
    work: float  # industrial activity factor


@dataclass(eq=False)
class Environment:
    """Temperature, humidity and NOx over the city.

    Args:
        geometry: fine grid.
        centre, industrial, park, road: (nx, ny) land-use fractions in [0, 1] (unsmoothed).
        config: the [environment] section.
        clock: scenario clock.
        car_cell_m: cell of the car-NOx grid, metres.
    """

    geometry: GridGeometry
    centre: FloatArray
    industrial: FloatArray
    park: FloatArray
    road: FloatArray
    config: EnvironmentConfig
    clock: Clock
    car_cell_m: float = 8.0
    _car: FloatArray = field(init=False, repr=False)
    _car_geom: GridGeometry = field(init=False, repr=False)
    _car_smooth: FloatArray | None = field(init=False, default=None, repr=False)
    _car_smooth_t_s: float = field(init=False, default=-np.inf, repr=False)
    _car_dirty: bool = field(init=False, default=False, repr=False)
    _lu_stack: FloatArray | None = field(init=False, default=None, repr=False)
    _lu_key: tuple[int, ...] = field(init=False, default=(), repr=False)
    _car_at_fine: tuple[FloatArray, ...] | None = field(init=False, default=None, repr=False)
    _tp: _TimeParts | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        r = round(self.config.smoothing_m / self.geometry.cell_m / 2.0)
        self.centre = box_blur(self.centre, r)
        self.industrial = box_blur(self.industrial, r)
        self.park = box_blur(self.park, r)
        self.road = box_blur(self.road, r)
        nx, ny = self.geometry.shape
        k = max(1, round(self.car_cell_m / self.geometry.cell_m))
        cell = k * self.geometry.cell_m
        self._car_geom = GridGeometry(self.geometry.origin_m, cell, (-(-nx // k), -(-ny // k)))
        self._car = np.zeros(self._car_geom.shape)

    # --- time parts ------------------------------------------------------------------------
    def _time_parts(self, t_s: float) -> _TimeParts:
        """The scalar, time-only parts of the fields at ``t_s``, computed once per time.

        Every field and every sample at the same ``t_s`` uses the same values (the calendar
        lookups and cosines are the costly part of a 10-point sample).
        """
        if self._tp is not None and self._tp.t_s == t_s:
            return self._tp
        c = self.config
        doy = self.clock.day_of_year(t_s)
        h = self.clock.hour(t_s)
        weekend = self.clock.weekend(t_s)
        year_phase = np.cos(2 * np.pi * (doy - 15.0) / 365.25)
        season_c = c.annual_mean_c - c.seasonal_amplitude_k * year_phase
        diurnal_k = c.diurnal_amplitude_k * np.cos(2 * np.pi * (h - 15.0) / 24.0)
        seasonal_rh_pct = 10.0 * year_phase
        traffic = 0.6 + 0.4 * max(_bump(h, 8.0, 2.0), _bump(h, 18.0, 2.0))
        work = 0.3 if weekend else 0.4 + 0.6 * (1.0 if 7.0 <= h < 19.0 else 0.0)
        self._tp = _TimeParts(t_s, season_c, diurnal_k, seasonal_rh_pct, traffic, work)
        return self._tp

    def _warming_k(self, c: FloatArray, i: FloatArray, p: FloatArray, r: FloatArray) -> FloatArray:
        cfg = self.config
        return cfg.centre_dt_k * c + cfg.industrial_dt_k * i + cfg.park_dt_k * p + cfg.road_dt_k * r

    # --- fields at points ------------------------------------------------------------------
    def _landuse_stack(self) -> FloatArray:
        """(nx, ny, 4) stack of the land-use fractions (centre, industrial, park, road)."""
        fields = (self.centre, self.industrial, self.park, self.road)
        key = tuple(id(f) for f in fields)
        if self._lu_stack is None or key != self._lu_key:
            # one stack: one gather per corner for all four fractions
            self._lu_stack = np.stack([np.asarray(f, dtype=np.float64) for f in fields], axis=-1)
            self._lu_key = key
        return self._lu_stack

    def _landuse(self, x_m: FloatArray, y_m: FloatArray) -> tuple[FloatArray, ...]:
        v = _bilinear_stack(self._landuse_stack(), self.geometry, x_m, y_m)
        return v[..., 0], v[..., 1], v[..., 2], v[..., 3]

    def temperature(self, x_m: FloatArray, y_m: FloatArray, t_s: float) -> FloatArray:
        """Air temperature, °C, at points (same shape as ``x_m``) and time ``t_s``."""
        c, i, p, r = self._landuse(x_m, y_m)
        tp = self._time_parts(t_s)
        return tp.season_c + tp.diurnal_k + self._warming_k(c, i, p, r)

    def humidity(self, x_m: FloatArray, y_m: FloatArray, t_s: float) -> FloatArray:
        """Relative humidity, %, in [2, 100], at points and time ``t_s``."""
        c, i, p, r = self._landuse(x_m, y_m)
        return self._humidity(self._time_parts(t_s), self._warming_k(c, i, p, r), p)

    def _humidity(self, tp: _TimeParts, warming_k: FloatArray, p: FloatArray) -> FloatArray:
        """Relative humidity, %, from the time parts, the warming (°C) and the park fraction."""
        cfg = self.config
        warm = tp.diurnal_k + warming_k
        rh = (
            cfg.humidity_mean_pct
            + tp.seasonal_rh_pct
            - cfg.humidity_per_k * warm
            + cfg.park_humidity_pct * p
        )
        return np.clip(rh, 2.0, 100.0)

    def _static_nox(self, tp: _TimeParts, c: FloatArray, i: FloatArray) -> FloatArray:
        cfg = self.config
        return (
            cfg.background_nox_ug_m3 * tp.traffic
            + cfg.industrial_nox_ug_m3 * tp.work * i
            + (cfg.centre_nox_ug_m3 * tp.traffic * c)
        )

    def _car_field(self, t_s: float) -> FloatArray:
        """The smoothed car-NOx field at ``t_s``: recomputed when emissions were added and at
        least ``car_refresh_s`` has passed since the last smoothing (it changes slowly)."""
        stale = t_s - self._car_smooth_t_s >= self.config.car_refresh_s - 1e-9
        if self._car_smooth is None or (self._car_dirty and stale):
            r = round(self.config.smoothing_m / self._car_geom.cell_m / 2.0)
            self._car_smooth = box_blur(self._car, max(r, 1))
            self._car_smooth_t_s = t_s
            self._car_dirty = False
        return self._car_smooth

    def pollution(self, x_m: FloatArray, y_m: FloatArray, t_s: float) -> FloatArray:
        """NOx concentration, µg/m³, at points and time ``t_s`` (car part: latest state)."""
        c, i, _p, _r = self._landuse(x_m, y_m)
        car = bilinear(self._car_field(t_s), self._car_geom, x_m, y_m)
        return self._static_nox(self._time_parts(t_s), c, i) + car

    def sample(
        self, x_m: FloatArray, y_m: FloatArray, t_s: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(temperature °C, relative humidity %, NOx µg/m³) at points, with one land-use lookup
        (what a drone's environmental probes read; same values as the three methods)."""
        tp = self._time_parts(t_s)
        x, y = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
        if x.ndim == 1 and x.shape == y.shape:  # the probes' case: one fused pass
            lu = _bilinear_stack(self._landuse_stack(), self.geometry, x, y)
            car = bilinear(self._car_field(t_s), self._car_geom, x, y)
            cfg = self.config
            consts = np.array(
                [
                    cfg.centre_dt_k,
                    cfg.industrial_dt_k,
                    cfg.park_dt_k,
                    cfg.road_dt_k,
                    tp.season_c + tp.diurnal_k,
                    tp.diurnal_k,
                    cfg.humidity_mean_pct + tp.seasonal_rh_pct,
                    cfg.humidity_per_k,
                    cfg.park_humidity_pct,
                    cfg.background_nox_ug_m3 * tp.traffic,
                    cfg.industrial_nox_ug_m3 * tp.work,
                    cfg.centre_nox_ug_m3 * tp.traffic,
                ]
            )
            out = np.empty((3, x.shape[0]))
            _point_fields_nb(lu, np.ascontiguousarray(car).reshape(-1), consts, out)
            return out[0], out[1], out[2]
        c, i, p, r = self._landuse(x_m, y_m)
        w = self._warming_k(c, i, p, r)
        temp = tp.season_c + tp.diurnal_k + w
        car = bilinear(self._car_field(t_s), self._car_geom, x_m, y_m)
        return temp, self._humidity(tp, w, p), self._static_nox(tp, c, i) + car

    def add_emissions(self, xy_m: FloatArray, nox_mg_s: FloatArray, dt_s: float) -> None:
        """Decay the car NOx by ``dt_s`` and add ``nox_mg_s`` (n,) emitted at ``xy_m`` (n, 2)."""
        self._car *= np.exp(-dt_s / self.config.car_decay_s)
        xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        if len(xy):
            g = self._car_geom
            idx = g.index_of(xy)
            ok = g.contains_index(idx)
            volume_m3 = g.cell_m**2 * self.config.mixing_height_m
            ug = np.asarray(nox_mg_s, dtype=np.float64)[ok] * dt_s * 1000.0
            np.add.at(self._car, (idx[ok, 0], idx[ok, 1]), ug / volume_m3)
        self._car_dirty = True

    # --- grids -----------------------------------------------------------------------------
    def _car_on_fine(self, car: FloatArray) -> FloatArray:
        """``bilinear(car, car_geom, fine centres)``: the corner indices and weights of the
        fine-grid centres are fixed, so they are computed once (same operations per call)."""
        if self._car_at_fine is None:
            xs, ys = self.geometry.centres()
            gx, gy = np.meshgrid(xs, ys, indexing="ij")
            g = self._car_geom
            fx = (np.asarray(gx, dtype=np.float64) - g.origin_m[0]) / g.cell_m - 0.5
            fy = (np.asarray(gy, dtype=np.float64) - g.origin_m[1]) / g.cell_m - 0.5
            nx, ny = g.shape
            fx = np.clip(fx, 0.0, nx - 1.0)
            fy = np.clip(fy, 0.0, ny - 1.0)
            i0 = (
                np.minimum(np.floor(fx).astype(np.int64), nx - 2)
                if nx > 1
                else np.zeros_like(fx, int)
            )
            j0 = (
                np.minimum(np.floor(fy).astype(np.int64), ny - 2)
                if ny > 1
                else np.zeros_like(fy, int)
            )
            tx, ty = fx - i0, fy - j0
            i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
            self._car_at_fine = (i0, j0, i1, j1, tx, ty, 1 - tx, 1 - ty)
        i0, j0, i1, j1, tx, ty, ux, uy = self._car_at_fine
        return (
            car[i0, j0] * ux * uy
            + car[i1, j0] * tx * uy
            + car[i0, j1] * ux * ty
            + car[i1, j1] * tx * ty
        )

    def grid(self, name: str, t_s: float) -> FloatArray:
        """Field ``name`` ('temperature', 'humidity', 'pollution') on the fine grid (nx, ny)."""
        c, i, p, r = self.centre, self.industrial, self.park, self.road
        tp = self._time_parts(t_s)
        if name == "temperature":
            return tp.season_c + tp.diurnal_k + self._warming_k(c, i, p, r)
        if name == "humidity":
            return self._humidity(tp, self._warming_k(c, i, p, r), p)
        if name == "pollution":
            car = self._car_on_fine(self._car_field(t_s))
            return self._static_nox(tp, c, i) + car
        raise KeyError(
            f"unknown environment field {name!r}; expected temperature, humidity, pollution"
        )
