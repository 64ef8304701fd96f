"""The analysis has no import cycles, and none runs through it between the packages.

The graph is read from the source (``ast``, every ``import`` statement, those inside functions
too), so a cycle hidden behind a lazy import is found as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("city", "swarmcity", "bridge", "analysis")


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return mods


def _graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (``from pkg import sub`` imports ``pkg.sub``)."""
    mods = _modules()

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                subs = [f"{node.module}.{a.name}" for a in node.names]
                names = [n for n in subs if n in mods]
                if len(names) < len(subs):  # names defined in the module itself
                    names.append(node.module)
            else:
                continue
            graph[m].update(t for n in names if (t := owner(n)) is not None and t != m)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _unit(module: str) -> str:
    """A module's package; bridge by its sub-packages (cosim, log, traffic, ...)."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "bridge" and len(parts) > 2 else parts[0]


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_analysis_modules() -> None:
    graph = _graph()
    assert "analysis.loader" in graph and "swarmcity.efficiency" in graph
    sub = {m: {t for t in ts if t.startswith("analysis")} for m, ts in graph.items()}
    sub = {m: ts for m, ts in sub.items() if m.startswith("analysis")}
    assert _cycles(sub) == []


def test_no_import_cycle_between_packages() -> None:
    units: dict[str, set[str]] = {}
    for m, ts in _graph().items():
        units.setdefault(_unit(m), set()).update(_unit(t) for t in ts if _unit(t) != _unit(m))
    assert _cycles(units) == []
    # the swarm and the window efficiency the co-simulation computes live stand alone
    assert not {u for u in units["swarmcity"] if u.startswith(("bridge", "analysis", "city"))}
    assert not {u for u in units["bridge.cosim"] if u.startswith("analysis")}
