"""Scores of finished evaluations, kept on disk, so that an interrupted ``swarmcity tune`` resumes.

Differential evolution with a fixed seed proposes the same candidates again when it is given the
same scores, and a run's score depends only on its code, scenario, overrides and seed (runs are
reproducible). So a tune that stops (Ctrl-C, a lost node, the end of a batch job) and is run again
with the same work directory reads the scores it had from here, repeats none of those runs, and
ends with exactly the result an uninterrupted tune would have had.

Layout: ``<work dir>/memo/<context>/<job>.json``, one small JSON file per finished evaluation.
``context`` is a digest of everything shared by the evaluations of one tune: the source of the
four packages (any edit of the code starts a new context, so a changed formula is never scored
by an old run), the scenario file's bytes, the task, the warm-up and the overrides of every
evaluation (files that the scenario or an override names, such as a network or a route file, are
taken by name, as the work directory's recorded traffic is). ``job`` is a digest of the
candidate's overrides, the seed and the traffic log's name.
Each file is written beside its final name and renamed, so a reader never sees half of one, and
any number of worker processes (local or on a cluster that shares the directory) can write at once.
Failed evaluations are not kept: a run that was killed is run again on resume.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

from swarmcity.files import replace_when_done
from swarmcity.provenance import code_digest


def _digest(parts: Sequence[object]) -> str:
    return hashlib.sha256(json.dumps(list(parts)).encode()).hexdigest()[:32]


def context_dir(
    work_dir: Path,
    scenario: str,
    task: str,
    warmup_s: float | None,
    overrides: Sequence[str],
    code: str | None = None,
) -> Path:
    """The directory of one tune's scores (see the module docstring); not created."""
    scen = hashlib.sha256(Path(scenario).read_bytes()).hexdigest()
    key = _digest([code or code_digest(), scen, task, warmup_s, list(overrides)])
    return work_dir / "memo" / key


def _job_path(ctx: str | Path, sets: Sequence[str], seed: int, log: str) -> Path:
    return Path(ctx) / f"{_digest([list(sets), int(seed), Path(log).name])}.json"


def recall(ctx: str | Path, sets: Sequence[str], seed: int, log: str) -> float | None:
    """The kept score of this evaluation, or None when it has not finished before."""
    try:
        rec = json.loads(_job_path(ctx, sets, seed, log).read_text())
    except (OSError, ValueError):
        return None  # absent, or unreadable: run it again
    f = rec.get("fitness") if isinstance(rec, dict) else None
    return float(f) if isinstance(f, (int, float)) and math.isfinite(f) else None


def keep(ctx: str | Path, sets: Sequence[str], seed: int, log: str, fitness: float) -> None:
    """Keep a finished evaluation's score (a non-finite one, a failed run, is not kept)."""
    if not math.isfinite(fitness):
        return
    path = _job_path(ctx, sets, seed, log)
    os.makedirs(path.parent, exist_ok=True)
    rec = {"fitness": fitness, "seed": int(seed), "overrides": list(sets), "log": Path(log).name}
    with replace_when_done(path, "w") as fh:
        json.dump(rec, fh)


def count(ctx: str | Path) -> int:
    """How many scores are kept in ``ctx``."""
    p = Path(ctx)
    return sum(1 for _ in p.glob("*.json")) if p.is_dir() else 0
