"""What a result was computed by: a digest of the project's source code.

Caches that outlive a process (the tune's kept scores, the sweep's per-log metrics, the built
city) are keyed by it, so an edit of a formula is never hidden behind a result of the old code.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

#: The project's packages (directories beside this package's).
PACKAGES = ("city", "swarmcity", "bridge", "analysis")


def code_digest(root: Path | None = None, packages: Sequence[str] = PACKAGES) -> str:
    """SHA-256 (hex) of the ``.py`` files of ``packages`` (directories, or single files,
    relative to ``root``; default: this checkout's :data:`PACKAGES`), in path order: it changes
    with any edit of that code, whether committed or not."""
    top = root or Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in packages:
        here = top / pkg
        for f in [here] if here.is_file() else sorted(here.rglob("*.py")):
            h.update(f.relative_to(top).as_posix().encode() + b"\0")
            h.update(f.read_bytes() + b"\0")
    return h.hexdigest()
