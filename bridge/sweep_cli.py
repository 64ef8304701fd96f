"""``swarmcity sweep`` and ``swarmcity tune`` (filled in by the experiments work)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the experiment sub-commands to the ``swarmcity`` parser."""
