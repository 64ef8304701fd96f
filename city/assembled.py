"""The assembled city, kept beside its built network, so that the next run loads it in one read.

Assembling a :class:`city.model.City` from its network (parsing the ``.net.xml``, rasterising
lanes and junctions, the bases, the demand tables, the environment fields) takes about 2.5 s for
the built-in city, a large share of a short run (a tune's evaluation, a test). The result
depends only on the network, the route file, the settings and the code, so it is kept as a
pickle in the network's build directory, under a digest of all four:

- the network's build digest (its content, :class:`city.build.BuildResult`);
- the bytes of the user's route file, if any;
- ``repr`` of the :class:`city.config.CitySettings` (frozen dataclasses: every field);
- the source of ``city/`` and ``swarmcity/`` (:func:`swarmcity.provenance.code_digest`), so an
  edit of a formula is never hidden behind a city assembled by the old code.

A pickle round trip is exact, so a run from a kept city is bit for bit the run from a fresh
one. The file is written beside its name and renamed (a concurrent run reads a whole file or
none); one that cannot be read is ignored and replaced. At most :data:`MAX_KEPT` are kept per
network, the least recently used go first; deleting the build cache deletes them too.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

from city.build import BuildResult
from city.config import CitySettings
from swarmcity.files import replace_when_done
from swarmcity.provenance import code_digest

#: The code an assembled city depends on.
CITY_CODE = ("city", "swarmcity")


@functools.lru_cache(maxsize=1)
def _code() -> str:
    return code_digest(packages=CITY_CODE)


def kept_path(build: BuildResult, settings: CitySettings) -> Path | None:
    """Where the city assembled from ``build`` with ``settings`` is kept; None when its route
    file cannot be read (assembling it then says what is wrong)."""
    h = hashlib.sha256()
    for part in (build.digest, repr(settings), _code()):
        h.update(part.encode() + b"\0")
    routes = settings.city.routes
    if routes:
        try:
            h.update(Path(routes).expanduser().read_bytes())
        except OSError:
            return None
    return build.directory / f"city-{h.hexdigest()[:24]}.pkl"


#: Kept cities per network: each edit of the code or new combination of settings adds one (the
#: built-in city's is about 6 MB); beyond this many, the least recently used are removed.
MAX_KEPT = 8


def recall(path: Path) -> Any | None:
    """The kept city at ``path``, or None (absent, or unreadable: assemble it again)."""
    try:
        with open(path, "rb") as fh:
            city = pickle.load(fh)
        os.utime(path)  # recently used
    except (
        OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError,
        ValueError, IndexError, KeyError,
    ):  # fmt: skip
        return None  # unreadable, truncated or from other classes: assemble it again
    return city


def keep(path: Path, city: Any) -> None:
    """Keep ``city`` at ``path`` (a city that cannot be written is simply not kept), and remove
    the least recently used kept cities of its network beyond :data:`MAX_KEPT`."""
    try:
        with replace_when_done(path, "wb") as fh:
            pickle.dump(city, fh, protocol=pickle.HIGHEST_PROTOCOL)
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        return
    try:
        kept = sorted(path.parent.glob("city-*.pkl"), key=lambda f: f.stat().st_mtime_ns)
        for old in kept[:-MAX_KEPT]:
            old.unlink(missing_ok=True)
    except OSError:
        pass  # another run pruned at the same time
