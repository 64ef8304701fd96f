"""Per-log reports for many logs at once: computed in parallel, cached per log on disk.

:func:`log_summaries` returns, for each log path, a :class:`Summary` (the report of
:func:`analysis.report.compute_report`, the run's scenario and the loader's warnings). Reports
are computed in worker processes (one per core) and cached under ``$SWARMCITY_CACHE/analysis``
(default ``~/.cache/swarmcity/analysis``), one JSON file per log, keyed by the log's resolved
path, size and modification time, the report options and a digest of the analysis code, so a
second ``compare`` over the same logs reads only the cache. Cache files are written to a
temporary name beside and renamed (a crash never leaves half a file), and a damaged cache file
is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmcity.files import replace_when_done

__all__ = ["Summary", "cache_dir", "log_summaries"]

#: Bump when the cached content changes meaning beyond what the code digest catches.
CACHE_VERSION = 1


@dataclass(frozen=True)
class Summary:
    """What ``compare`` needs of one log.

    Attributes:
        path: the log file.
        report: :func:`analysis.report.compute_report` of it (JSON-ready dict).
        scenario: the resolved scenario stored in the log.
        warnings: what the reader and the loader warned about.
        cached: whether it came from the cache.
    """

    path: str
    report: dict[str, Any]
    scenario: dict[str, Any]
    warnings: list[str]
    cached: bool = False


def cache_dir() -> Path:
    """The analysis cache directory (``$SWARMCITY_CACHE/analysis`` or
    ``~/.cache/swarmcity/analysis``)."""
    root = os.environ.get("SWARMCITY_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "swarmcity"
    return base / "analysis"


#: The code a log's report is computed by: the analysis, the swarm's formulas it calls
#: (window efficiency, ages, health, suppression, ...) and the log reader.
REPORT_CODE = ("analysis", "swarmcity", "bridge/log/reader.py")


def _code_digest() -> str:
    """Digest of :data:`REPORT_CODE` and :data:`CACHE_VERSION` (a code change invalidates the
    cache; :func:`swarmcity.provenance.code_digest`)."""
    from swarmcity.provenance import code_digest

    code = code_digest(packages=REPORT_CODE)
    return hashlib.sha256(f"{CACHE_VERSION}:{code}".encode()).hexdigest()[:16]


def _key(path: Path, options: dict[str, Any], code: str) -> str | None:
    try:
        st = path.stat()
    except OSError:
        return None
    ident = json.dumps(
        [str(path.resolve()), st.st_size, st.st_mtime_ns, options, code], sort_keys=True
    )
    return hashlib.sha256(ident.encode()).hexdigest()


def _jsonable(o: Any) -> Any:
    import math

    import numpy as np

    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    return o


def _compute(path: str, options: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], list]:
    """Worker: (report, scenario, warnings) of one log; errors come back as an ``error`` key."""
    import warnings

    from analysis.loader import load_log
    from analysis.report import compute_report
    from swarmcity.errors import SwarmCityError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = load_log(path)
        rep = compute_report(d, window_s=options["window_s"], age=options["age"])
    except SwarmCityError as exc:
        return {"error": str(exc)}, {}, []
    return _jsonable(rep), _jsonable(dict(d.run.scenario)), list(d.warnings)


def _read_cache(f: Path) -> dict[str, Any] | None:
    try:
        with open(f, "rb") as fh:
            c = json.load(fh)
        if isinstance(c, dict) and {"report", "scenario", "warnings"} <= set(c):
            return c
    except (OSError, ValueError):
        pass
    return None


def _write_cache(f: Path, content: dict[str, Any]) -> None:
    try:
        f.parent.mkdir(parents=True, exist_ok=True)
        with replace_when_done(f, "w") as fh:
            json.dump(content, fh)
    except OSError as exc:  # a read-only cache is no reason to fail the comparison
        print(f"swarmcity: warning: cannot write the analysis cache {f}: {exc}", file=sys.stderr)


def log_summaries(
    paths: Sequence[str | os.PathLike[str]],
    *,
    window_s: float = 30.0,
    age: bool = True,
    workers: int | None = None,
    use_cache: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> list[Summary]:
    """Summaries of ``paths``, in order (see the module docstring).

    Args:
        paths: the logs.
        window_s, age: options of :func:`analysis.report.compute_report`.
        workers: worker processes (default: the machine's cores, at most one per log to do).
        use_cache: read and write the cache.
        progress: called with (done, total) as logs finish.

    Raises:
        SwarmCityError: a log cannot be read (the message names it).
    """
    from swarmcity.errors import LogFormatError

    options = {"window_s": float(window_s), "age": bool(age)}
    code = _code_digest()
    out: list[Summary | None] = [None] * len(paths)
    todo: list[tuple[int, str, Path | None]] = []
    root = cache_dir()
    for i, p in enumerate(paths):
        key = _key(Path(p), options, code) if use_cache else None
        f = root / f"{key}.json" if key else None
        c = _read_cache(f) if f is not None else None
        if c is not None:
            out[i] = Summary(str(p), c["report"], c["scenario"], c["warnings"], cached=True)
        else:
            todo.append((i, str(p), f))
    done = len(paths) - len(todo)
    if progress:
        progress(done, len(paths))

    def finish(i: int, p: str, f: Path | None, res: tuple[dict, dict, list]) -> None:
        nonlocal done
        rep, scen, warns = res
        if "error" in rep:
            raise LogFormatError(rep["error"])
        out[i] = Summary(p, rep, scen, warns)
        if f is not None:
            _write_cache(f, {"report": rep, "scenario": scen, "warnings": warns})
        done += 1
        if progress:
            progress(done, len(paths))

    n_workers = min(len(todo), workers or os.cpu_count() or 1)
    if n_workers <= 1:
        for i, p, f in todo:
            finish(i, p, f, _compute(p, options))
    else:
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            futs = [(i, p, f, pool.submit(_compute, p, options)) for i, p, f in todo]
            for i, p, f, fut in futs:
                finish(i, p, f, fut.result())
    return [s for s in out if s is not None]
