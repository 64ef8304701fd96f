"""The validated frozen-dataclass configuration loader."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import pytest

from swarmcity.config import apply_overrides, from_mapping, param, to_mapping
from swarmcity.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    speed_m_s: float = param(5.0, lo=0.0, lo_open=True, doc="nominal speed")
    mode: Literal["a", "b"] = param("a")


@dataclass(frozen=True)
class Outer:
    drones: int = param(10, lo=0)
    bases: tuple[tuple[float, float], ...] = param(((1.0, 2.0),))
    inner: Inner = param(factory=Inner)


def test_defaults_and_round_trip() -> None:
    cfg = from_mapping(Outer, {})
    assert cfg.inner.speed_m_s == 5.0
    again = from_mapping(Outer, to_mapping(cfg))
    assert again == cfg


def test_int_promoted_to_float_and_lists_to_tuples() -> None:
    cfg = from_mapping(Outer, {"inner": {"speed_m_s": 3}, "bases": [[0, 0], [1, 1]]})
    assert isinstance(cfg.inner.speed_m_s, float)
    assert cfg.bases == ((0.0, 0.0), (1.0, 1.0))


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        ({"dronez": 3}, "dronez", "unknown field"),
        ({"drones": "ten"}, "drones", "integer"),
        ({"drones": -1}, "drones", "[0, inf]"),
        ({"inner": {"speed_m_s": 0}}, "inner.speed_m_s", "(0.0, inf]"),
        ({"inner": {"mode": "c"}}, "inner.mode", "one of"),
        ({"bases": [[0, 0, 0]]}, "bases[0]", "2 values"),
    ],
)
def test_errors_name_source_field_and_expectation(data: dict, field: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        from_mapping(Outer, data, source="scenarios/x.toml")
    assert info.value.field == field
    assert "scenarios/x.toml" in str(info.value)
    assert words in str(info.value)


def test_overrides_parse_toml_values() -> None:
    data = apply_overrides({}, ["inner.speed_m_s=2.5", "drones=4", "inner.mode=b"])
    cfg = from_mapping(Outer, data, source="--set")
    assert cfg.drones == 4 and cfg.inner.speed_m_s == 2.5 and cfg.inner.mode == "b"
    with pytest.raises(ConfigError):
        apply_overrides({}, ["novalue"])
