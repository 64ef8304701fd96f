"""The assembled city is kept beside its network and read back bit for bit (city.assembled)."""

from __future__ import annotations

import dataclasses
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import city.model as model
from city import assembled
from city.build import BuildResult
from city.config import load_city_settings
from city.model import City, load_city


def _same(a: Any, b: Any, where: str = "city") -> None:
    """Assert that two assembled cities (or parts) hold the same values, arrays exactly."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def test_a_second_load_reads_the_kept_city_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = load_city_settings({"city": {"cache_dir": str(tmp_path)}})
    first = load_city(settings)
    (kept,) = first.build.directory.glob("city-*.pkl")
    assembled_calls: list[int] = []
    real = model._assemble

    def counting(*args: Any) -> City:
        assembled_calls.append(1)
        return real(*args)

    monkeypatch.setattr(model, "_assemble", counting)
    again = load_city(settings)
    assert assembled_calls == []  # read back, not assembled
    for f in dataclasses.fields(City):
        if f.name not in ("build", "stats"):
            _same(getattr(first, f.name), getattr(again, f.name), f.name)
    assert again.build.digest == first.build.digest and again.build.cached
    # another setting is another city
    other = load_city(load_city_settings({"city": {"cache_dir": str(tmp_path), "n_bases": 3}}))
    assert assembled_calls == [1] and len(other.bases_m) == 3
    # force_build assembles again; a damaged file is ignored and replaced
    load_city(settings, force_build=True)
    assert assembled_calls == [1, 1]
    kept.write_bytes(b"not a pickle")
    load_city(settings)
    assert assembled_calls == [1, 1, 1]
    load_city(settings)
    assert assembled_calls == [1, 1, 1]


def test_the_kept_name_follows_the_route_file_and_the_settings(tmp_path: Path) -> None:
    build = BuildResult(tmp_path / "city.net.xml", tmp_path, "d1", 0.0, True)
    routes = tmp_path / "r.rou.xml"
    routes.write_text("<routes/>")
    net = tmp_path / "own.net.xml"  # only named here: kept_path reads the route file alone
    s = load_city_settings({"city": {"net": str(net), "routes": str(routes)}})
    a = assembled.kept_path(build, s)
    assert a is not None and a.parent == tmp_path and a == assembled.kept_path(build, s)
    routes.write_text("<routes> </routes>")
    assert assembled.kept_path(build, s) != a
    other = dataclasses.replace(build, digest="d2")
    assert assembled.kept_path(other, s) not in (a, assembled.kept_path(build, s))
    routes.unlink()  # unreadable: not kept (assembling it says what is wrong)
    assert assembled.kept_path(build, s) is None


def test_at_most_max_kept_cities_stay_the_least_recently_used_go(tmp_path: Path) -> None:
    n = assembled.MAX_KEPT + 2
    files = [tmp_path / f"city-{i:02d}.pkl" for i in range(n)]
    for i, f in enumerate(files):  # kept earlier, oldest first
        f.write_bytes(pickle.dumps({"i": i}))
        os.utime(f, ns=(i * 10**9, i * 10**9))
    assert assembled.recall(files[0]) == {"i": 0}  # used now: the most recent
    assembled.keep(tmp_path / "city-new.pkl", {"i": "new"})
    left = sorted(f.name for f in tmp_path.glob("city-*.pkl"))
    assert len(left) == assembled.MAX_KEPT
    assert "city-new.pkl" in left and files[0].name in left
    assert files[1].name not in left and files[2].name not in left and files[3].name not in left


def test_a_truncated_or_foreign_file_is_not_a_kept_city(tmp_path: Path) -> None:
    whole = pickle.dumps({"a": np.arange(1000.0)}, protocol=pickle.HIGHEST_PROTOCOL)
    f = tmp_path / "city-x.pkl"
    for cut in (1, len(whole) // 3, len(whole) - 1):
        f.write_bytes(whole[:cut])
        assert assembled.recall(f) is None, cut
    f.write_bytes(whole)
    assert np.array_equal(assembled.recall(f)["a"], np.arange(1000.0))
