"""The sweep's per-log metrics cache (``LOG.metrics.json``) is keyed by the log and by the code."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

import analysis.loader
import analysis.report
from bridge.experiments import results as R
from swarmcity import provenance


def test_metrics_are_cached_per_log_and_recomputed_when_the_code_changes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / "run.mcap"
    log.write_bytes(b"not read: the report is replaced below")
    calls: list[int] = []

    def fake_key_metrics(rep: Any) -> dict[str, Any]:
        calls.append(1)
        return dict.fromkeys(R.METRIC_COLUMNS, float(len(calls)))

    monkeypatch.setattr(analysis.loader, "load_log", lambda p: p)
    monkeypatch.setattr(analysis.report, "compute_report", lambda d: {})
    monkeypatch.setattr(R, "key_metrics", fake_key_metrics)
    R.metrics_code.cache_clear()
    first = R.log_metrics(log)
    assert calls == [1] and first["E_mean"] == 1.0
    assert R.log_metrics(log) == first and calls == [1]  # read from the cache
    stamp = json.loads((tmp_path / "run.mcap.metrics.json").read_text())["stamp"]
    assert stamp[2] == R.metrics_code() and len(stamp[2]) == 16
    # an edit of the metrics' code (a new digest) computes them again
    monkeypatch.setattr(provenance, "code_digest", lambda **kw: "f" * 64)
    R.metrics_code.cache_clear()
    try:
        again = R.log_metrics(log)
        assert calls == [1, 1] and again["E_mean"] == 2.0
        assert R.log_metrics(log) == again and calls == [1, 1]
    finally:
        R.metrics_code.cache_clear()


def test_the_metrics_code_covers_the_analysis_and_the_swarm_formulas() -> None:
    assert set(R.METRICS_CODE) >= {"analysis", "swarmcity"}
    root = Path(R.__file__).resolve().parents[2]
    for d in R.METRICS_CODE:
        assert (root / d).is_file() or any((root / d).glob("*.py")), d
    assert Path(R.__file__).resolve() in {(root / d).resolve() for d in R.METRICS_CODE}
