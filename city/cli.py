"""Sub-commands of the ``city`` package (filled in by the city work)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this package's sub-commands to the ``swarmcity`` parser."""
