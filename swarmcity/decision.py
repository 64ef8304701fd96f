"""Fusion of behaviour scores and the goal-cell argmax, and the fused kernel (spec §3.3).

V(j) = sum_k w_k b_k(j), weights normalised to sum 1; g_new = argmax_j V(j) over valid candidates,
ties broken uniformly at random with the agent's decision stream (excerpt §11.2.1: the highest
punctuation wins; normalisation and ties are design choices). :func:`fuse_row` and
:func:`argmax_ties_row` state the two rules; :func:`fuse` and :func:`argmax_ties` apply them to
(D, ...) arrays (for strategies of their own).

:func:`fused_kernel` builds, for a tuple of behaviour scorers (the content of
``swarmcity.behaviours.BEHAVIOURS``), one numba kernel that calls every scorer, then the two
rules, for all deciding rows in one call. Its source is generated and written to a file named
by a digest of the generated text and of the source files of the scorers and of the modules it
calls, so numba's on-disk cache is reused across runs and an edit of any formula compiles anew.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numba import njit
from numba.extending import is_jitted
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = [
    "FusedKernel",
    "argmax_ties",
    "argmax_ties_row",
    "fuse",
    "fuse_row",
    "fused_kernel",
    "normalise_weights",
]

_jit = njit(cache=True, nogil=True, error_model="numpy")


def normalise_weights(weights: Sequence[float] | FloatArray) -> FloatArray:
    """w / sum(w) (weights >= 0, not all zero)."""
    w = np.asarray(weights, dtype=np.float64)
    if np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be >= 0 and not all zero")
    return w / w.sum()


@_jit
def fuse_row(scores: FloatArray, weights: FloatArray, valid: BoolArray, values: FloatArray) -> None:
    """V(j) = sum_k w_k b_k(j) (summed in the order k = 1..B) for scores (B, C) and normalised
    weights (B,) into values (C,); -inf at invalid candidates."""
    for j in range(scores.shape[1]):
        v = 0.0
        for b in range(scores.shape[0]):
            v = v + weights[b] * scores[b, j]
        values[j] = v if valid[j] else -math.inf


@_jit
def argmax_ties_row(values: FloatArray, u_tie: float) -> tuple[int, bool]:
    """(index of the best finite value of ``values`` (C,), tie): among the n equal maxima the
    one of rank min(floor(u_tie n), n - 1), u_tie in [0, 1); -1 when no value is finite."""
    top = -math.inf
    for j in range(values.shape[0]):
        top = max(top, values[j])
    n_top = 0
    for j in range(values.shape[0]):
        if values[j] == top and math.isfinite(values[j]):
            n_top += 1
    pick = min(int(u_tie * n_top), max(n_top - 1, 0))
    rank = -1
    for j in range(values.shape[0]):
        if values[j] == top and math.isfinite(values[j]):
            rank += 1
            if rank == pick:
                return j, n_top > 1
    return -1, False


@_jit
def choose_row(
    scores: FloatArray, weights: FloatArray, valid: BoolArray, u_tie: float, values: FloatArray
) -> tuple[int, bool]:
    """Fusion then argmax of one decision row: :func:`fuse_row`, :func:`argmax_ties_row`."""
    fuse_row(scores, weights, valid, values)
    return argmax_ties_row(values, u_tie)


@_jit
def _fuse_rows(
    scores: FloatArray, weights: FloatArray, valid: BoolArray, values: FloatArray
) -> None:
    for d in range(scores.shape[0]):
        fuse_row(scores[d], weights, valid[d], values[d])


@_jit
def _argmax_rows(values: FloatArray, u_tie: FloatArray, idx: IntArray, tie: BoolArray) -> None:
    for d in range(values.shape[0]):
        idx[d], tie[d] = argmax_ties_row(values[d], u_tie[d])


def fuse(scores: FloatArray, weights: Sequence[float] | FloatArray, valid: BoolArray) -> FloatArray:
    """V (D, C) = sum_k w_k b_k over scores (D, B, C), weights normalised; -inf at invalid."""
    s = np.ascontiguousarray(scores, dtype=np.float64)
    values = np.empty((s.shape[0], s.shape[2]))
    _fuse_rows(s, normalise_weights(weights), np.ascontiguousarray(valid, dtype=bool), values)
    return values


def argmax_ties(values: FloatArray, u_tie: FloatArray) -> tuple[IntArray, BoolArray]:
    """Index of the best candidate per row (D, C), ties uniform by ``u_tie`` (D,) in [0, 1).

    Returns (idx (D,), tie (D,) bool). Rows with no finite value return -1.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    idx = np.empty(v.shape[0], dtype=np.int64)
    tie = np.empty(v.shape[0], dtype=bool)
    _argmax_rows(v, np.ascontiguousarray(u_tie, dtype=np.float64), idx, tie)
    return idx, tie


# ------------------------------------------------------------------ the fused kernel
_ARRAYS = (
    "owner task goal prev has_prev cand valid c_goal c_cand q ok nxt "
    "f_env f_tl1 f_tl2 f_pl1 f_pl2 kappa d_inv valid_cells ff u_random d_r n_s d_b "
    "w8 w_nb w_ff"
)
_DUMMY_MAP = np.zeros((1, 1, 1))
_NO_EXTRA = np.zeros((0, 0, 8))
#: Modules the generated kernel calls: an edit of any of them names a new kernel file.
_KERNEL_MODULES = ("swarmcity.behaviours", "swarmcity.decision", "swarmcity.pairwise")


class FusedKernel:
    """The fused scorer of one tuple of behaviours: ``kernel(ctx, w, kappa, u_tie)`` returns
    (scores (D, B, 8), values (D, 8), idx (D,), tie (D,)).

    Numba row scorers run inside the kernel; Python scorers ``fn(ctx) -> (D, 8)`` are called
    first and their scores copied in at their place in the fusion order.
    """

    def __init__(self, scorers: tuple[Callable[..., Any], ...], jit_fn: Callable[..., None]):
        self.scorers = scorers
        self.python = tuple(s for s in scorers if not is_jitted(s))
        self._fn = jit_fn
        self._w8 = np.empty((6, 8))  # scratch of the scorers (DecisionArrays.w8)

    def __call__(
        self, ctx: Any, weights: FloatArray, kappa: FloatArray, u_tie: FloatArray
    ) -> tuple[FloatArray, FloatArray, IntArray, BoolArray]:
        d = len(ctx.agent)
        if self.python:
            extra = np.empty((d, len(self.python), 8))
            for x, fn in enumerate(self.python):
                extra[:, x, :] = fn(ctx)
        else:
            extra = _NO_EXTRA
        scores = np.empty((d, len(self.scorers), 8))
        values = np.empty((d, 8))
        idx = np.empty(d, dtype=np.int64)
        tie = np.empty(d, dtype=bool)
        co = ctx.coarse
        bp = ctx.params
        self._fn(
            ctx.owner, ctx.task, ctx.goal, ctx.prev, ctx.has_prev, ctx.cand, ctx.valid,
            ctx.c_goal_m, ctx.c_cand_m, np.ascontiguousarray(ctx.nbr_q_m), ctx.nbr_ok,
            np.ascontiguousarray(ctx.nbr_next), co.get("environment/P", _DUMMY_MAP),
            co.get("traffic/L1", _DUMMY_MAP), co.get("traffic/L2", _DUMMY_MAP),
            co.get("pedestrians/L1", _DUMMY_MAP), co.get("pedestrians/L2", _DUMMY_MAP), kappa,
            ctx.d_inv_cell_m, ctx.valid_cells, ctx.ff_offsets, np.ascontiguousarray(ctx.u_random),
            float(bp.d_r_m), int(bp.n_s), float(bp.d_b_m), self._w8,
            np.empty(ctx.nbr_q_m.shape[1]), np.empty(len(ctx.ff_offsets)), extra, weights,
            np.ascontiguousarray(u_tie, dtype=np.float64), scores, values, idx, tie,
        )  # fmt: skip
        return scores, values, idx, tie


_KERNELS: dict[tuple[Any, ...], FusedKernel] = {}


def fused_kernel(scorers: Sequence[Callable[..., Any]]) -> FusedKernel:
    """The fused kernel of ``scorers`` (in fusion order), built once per tuple and process."""
    key = tuple(scorers)
    kern = _KERNELS.get(key)
    if kern is None:
        kern = _KERNELS[key] = FusedKernel(key, _build(key))
    return kern


def _kernel_source(scorers: tuple[Callable[..., Any], ...], cache: bool) -> str:
    lines = []
    x = 0
    for b, fn in enumerate(scorers):
        if is_jitted(fn):
            lines.append(f"        s{b}(k, d, scores[d, {b}])")
        else:
            lines.append(f"        scores[d, {b}, :] = extra[d, {x}, :]")
            x += 1
    args = ", ".join(_ARRAYS.split())
    return (
        '"""Generated by swarmcity.decision.fused_kernel (do not edit: edit the behaviours)."""\n'
        "from numba import njit\n\n"
        "from swarmcity.behaviours import DecisionArrays\n"
        "from swarmcity.decision import choose_row\n\n\n"
        f'@njit(cache={cache}, nogil=True, error_model="numpy")\n'
        f"def kernel({args}, extra, weights, u_tie, scores, values, idx, tie):\n"
        f"    k = DecisionArrays({args})\n"
        "    for d in range(goal.shape[0]):\n"
        + "\n".join(lines)
        + "\n        idx[d], tie[d] = choose_row(\n"
        "            scores[d], weights, valid[d], u_tie[d], values[d]\n        )\n"
    )


def _source_file(obj: Any) -> Path | None:
    try:
        f = inspect.getsourcefile(getattr(obj, "py_func", obj))
    except (TypeError, OSError):
        return None
    return Path(f) if f and Path(f).is_file() else None


def _kernel_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    for d in (base / "swarmcity" / "kernels", Path(tempfile.gettempdir()) / "swarmcity-kernels"):
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    raise OSError("no writable folder for the fused kernel's source")


def _build(scorers: tuple[Callable[..., Any], ...]) -> Callable[..., None]:
    """Generate, write (once per digest) and load the kernel module of ``scorers``."""
    files = [_source_file(importlib.import_module(m)) for m in _KERNEL_MODULES]
    files += [_source_file(fn) for fn in scorers if is_jitted(fn)]
    cache = all(f is not None for f in files)
    src = _kernel_source(scorers, cache)
    glb = {f"s{b}": fn for b, fn in enumerate(scorers)}
    if not cache:  # a scorer without a source file (e.g. typed in a notebook): compile anew
        mod = ModuleType("swarmcity_fused_kernel")
        mod.__dict__.update(glb)
        exec(compile(src, "<swarmcity fused kernel>", "exec"), mod.__dict__)
        return mod.kernel
    h = hashlib.sha256(src.encode())
    for fn in scorers:
        h.update(f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', '')}".encode())
    for f in files:
        h.update(f.read_bytes())  # type: ignore[union-attr]
    name = f"fused_{h.hexdigest()[:20]}"
    path = _kernel_dir() / f"{name}.py"
    if not path.is_file():  # write beside and rename: concurrent runs may build the same one
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    mod.__dict__.update(glb)
    sys.modules[name] = mod  # numba's cache finds the module of a cached kernel by its name
    spec.loader.exec_module(mod)
    return mod.kernel
