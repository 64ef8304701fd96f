"""Load user code named by a string: ``path/to/file.py:Name`` or ``package.module:Name``.

Strategies (``run.strategy``, ``--strategy``, a sweep's ``strategies``) are a registered name
("bbsva", "random", ...) or such a string; :func:`resolve_strategy` turns either into the class
the swarm instantiates, checking it against :class:`swarmcity.strategy_api.Strategy`. A ``.py``
path is relative to the working directory. Every mistake (no file, no module, no such class, an
error while importing it, a class that lacks members of the interface) is a
:class:`~swarmcity.errors.ConfigError` naming the string and what was expected (exit 2).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from swarmcity.errors import ConfigError

__all__ = ["is_plugin", "load_object", "strategy_label"]

_FILE_MODULES: dict[Path, ModuleType] = {}


def is_plugin(spec: str) -> bool:
    """Whether ``spec`` names user code (``where:Name``) rather than a registered name."""
    return ":" in spec


def _load_module(where: str, spec: str, field: str) -> ModuleType:
    if where.endswith(".py") or "/" in where or "\\" in where:
        path = Path(where).expanduser().resolve()
        if not path.is_file():
            raise ConfigError("", field, f"{spec!r}: file {where!r} not found (from {Path.cwd()})")
        mod = _FILE_MODULES.get(path)
        if mod is not None:
            return mod
        digest = hashlib.sha256(str(path).encode()).hexdigest()[:10]
        stem = re.sub(r"\W", "_", path.stem)
        name = f"swarmcity_plugin_{stem}_{digest}"
        loader_spec = importlib.util.spec_from_file_location(name, path)
        if loader_spec is None or loader_spec.loader is None:
            raise ConfigError("", field, f"{spec!r}: {where!r} is not a Python file")
        mod = importlib.util.module_from_spec(loader_spec)
        sys.modules[name] = mod  # dataclasses, pickling and numba's cache look modules up
        try:
            loader_spec.loader.exec_module(mod)
        except Exception as exc:  # the user's code failed: say where and what
            del sys.modules[name]
            raise ConfigError(
                "", field, f"{spec!r}: importing {where} failed: {type(exc).__name__}: {exc}"
            ) from None
        _FILE_MODULES[path] = mod
        return mod
    try:
        return importlib.import_module(where)
    except ModuleNotFoundError as exc:
        raise ConfigError(
            "", field, f"{spec!r}: no module {exc.name!r} (a file needs its .py suffix)"
        ) from None
    except Exception as exc:
        raise ConfigError(
            "", field, f"{spec!r}: importing {where} failed: {type(exc).__name__}: {exc}"
        ) from None


def load_object(spec: str, field: str = "strategy") -> Any:
    """The object ``Name`` of ``file.py:Name`` or ``module:Name``; ConfigError (field ``field``)
    when the file, module or name does not exist or the import fails."""
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise ConfigError(
            "", field, f"expected 'path/to/file.py:ClassName' or 'module:ClassName', got {spec!r}"
        )
    mod = _load_module(where, spec, field)
    try:
        return getattr(mod, name)
    except AttributeError:
        public = sorted(n for n, v in vars(mod).items() if isinstance(v, type) and n[:1] != "_")
        found = ", ".join(public) or "none"
        raise ConfigError(
            "", field, f"{spec!r}: {where} has no {name!r} (classes defined there: {found})"
        ) from None


def strategy_label(spec: str) -> str:
    """A file-name-safe label of a strategy string: the name itself for a registered strategy,
    ``<file or module>.<Class>`` for user code (``d/my.py:Lawn`` -> ``my.Lawn``)."""
    if not is_plugin(spec):
        return spec
    where, _, name = spec.rpartition(":")
    stem = Path(where).stem if where.endswith(".py") else where
    return re.sub(r"[^\w.-]", "_", f"{stem}.{name}")
