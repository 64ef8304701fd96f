"""Offline analysis of SwarmCity MCAP logs: metrics, maps, plots, comparisons. No SUMO here.

From Python (a notebook)::

    import analysis
    log = analysis.open_log("out/traffic.mcap")   # analysis.api.Log
    log.report()["cars"]["eta_final"]
"""

from __future__ import annotations

from typing import Any

__all__ = ["open_log"]


def open_log(path: Any) -> Any:
    """Open a log for analysis: see :func:`analysis.api.open_log`."""
    from analysis.api import open_log as _open

    return _open(path)
