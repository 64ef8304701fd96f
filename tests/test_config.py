"""The validated frozen-dataclass configuration loader."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import pytest

from swarmcity.config import Config, apply_overrides, from_mapping, param, to_mapping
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


@dataclass(frozen=True)
class Checked(Config):
    speed_m_s: float = param(5.0, lo=0.0, lo_open=True, hi=30.0, doc="nominal speed")
    range_m: float = param(math.inf, lo=0.0, doc="inf = no limit")
    bases: tuple[tuple[float, float], ...] = param(((1.0, 2.0),))

    def validate(self) -> None:
        if self.speed_m_s > self.range_m:
            raise ConfigError("", "speed_m_s", "must not exceed range_m")


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_numbers_must_be_finite_unless_the_default_is_inf(bad: float) -> None:
    with pytest.raises(ConfigError, match="speed_m_s") as info:
        from_mapping(Checked, {"speed_m_s": bad}, source="s.toml")
    assert "finite" in str(info.value) or "NaN" in str(info.value)
    with pytest.raises(ConfigError, match="bases"):
        from_mapping(Checked, {"bases": [[0.0, bad]]})
    assert from_mapping(Checked, {"range_m": math.inf}).range_m == math.inf
    with pytest.raises(ConfigError, match="range_m"):  # inf allowed, not -inf (below lo)
        from_mapping(Checked, {"range_m": -math.inf})
    with pytest.raises(ConfigError, match="range_m"):  # never NaN
        from_mapping(Checked, {"range_m": math.nan})


def test_huge_integer_for_a_float_is_an_error_not_an_overflow() -> None:
    with pytest.raises(ConfigError, match="finite"):
        from_mapping(Checked, {"speed_m_s": 10**400})


def test_construction_and_replace_are_validated() -> None:
    """Validation runs in __post_init__: direct construction and dataclasses.replace too."""
    ok = Checked(speed_m_s=3)
    assert isinstance(ok.speed_m_s, float)
    with pytest.raises(ConfigError, match=r"\(0\.0, 30\.0\]"):
        dataclasses.replace(ok, speed_m_s=1e6)
    with pytest.raises(ConfigError, match="must not exceed range_m"):
        dataclasses.replace(ok, range_m=1.0)
    with pytest.raises(ConfigError, match="expected a number"):
        Checked(speed_m_s="fast")  # type: ignore[arg-type]
    assert Checked(bases=[[0, 0]]).bases == ((0.0, 0.0),)  # type: ignore[arg-type]
    # from_mapping names the source and the dotted field of an error found in __post_init__
    with pytest.raises(ConfigError) as info:
        from_mapping(Checked, {"speed_m_s": 9.0, "range_m": 2.0}, source="f.toml", prefix="a")
    assert info.value.source == "f.toml" and info.value.field == "a.speed_m_s"
