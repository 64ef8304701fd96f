"""Fuzz ``swarmcity run`` and ``swarmcity report`` (issue 11 item 6).

Hypothesis draws scenario values and ``--set`` strings (inf, nan, empty, huge, negative, wrong
types, unknown fields, bad sections) and calls the CLI in-process (``bridge.cli.main``). Every
example must end with exit 0 or 2, never an uncaught exception or a traceback on stderr, and
never touch an existing file: a sentinel log at ``--out`` keeps its bytes unless the run
succeeded (then it is a complete log), and a sentinel beside it always keeps its bytes.

Runs use the plain-area ``scenarios/surveillance.toml`` (no SUMO) with a few drones and a short
mission, so a valid example costs about a second. ``SWARMCITY_FUZZ_EXAMPLES`` sets the number of
examples of each test (default 100; the issue's check used 500), ``SWARMCITY_FUZZ_RANDOM=1`` draws
new examples (else the same ones every time), ``SWARMCITY_FUZZ_SHRINK=1`` shrinks a failure.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from bridge.cli import main
from bridge.cosim.scenario import Scenario
from swarmcity.config import describe

ROOT = Path(__file__).resolve().parents[2]
SURVEILLANCE = ROOT / "scenarios" / "surveillance.toml"
EXAMPLES = int(os.environ.get("SWARMCITY_FUZZ_EXAMPLES", "100"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=os.environ.get("SWARMCITY_FUZZ_RANDOM", "") == "",
    # shrinking a failing run costs minutes; the unshrunk failing input is printed anyway
    phases=[Phase.explicit, Phase.reuse, Phase.generate]
    + ([Phase.shrink] if os.environ.get("SWARMCITY_FUZZ_SHRINK") else []),
)

#: Every dotted field of a scenario (-> repr of its default), and the sections that hold them.
DEFAULTS = {name: default for name, default, _doc in describe(Scenario)}
FIELDS = sorted(DEFAULTS)
SECTIONS = sorted({f.rsplit(".", 1)[0] for f in FIELDS if "." in f})
#: Fields left to the CLI options of every example, so that valid runs stay tiny and plain-area
#: (run.task would start SUMO, run.out is the sentinel checked below).
PINNED = ("run.task", "run.out", "run.duration_s", "run.drones")

SPECIAL = [
    "inf", "-inf", "+inf", "nan", "-nan", "", " ", "1e308", "-1e308", "1e400", "-1e400",
    "0", "-0.0", "-1", "-3", "1", "0.5", "3", "1e6", "1e-300", "5e-324",
    "99999999999999999999", "-99999999999999999999", "9223372036854775807",
    "true", "false", '"text"', "'x'", "[]", "[1, 2]", "[[0, 0]]", "[inf]", "[nan, 1]",
    '["a"]', "{}", "{a = 1}", "=", "[", "x y", "1979-05-27", "08:00", "25:99",
]  # fmt: skip

text = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    max_size=12,
)
number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.floats(min_value=-1e4, max_value=1e4).map(lambda x: f"{x:g}"),
)
value = st.one_of(st.sampled_from(SPECIAL), number, text)


def near_default(default: str) -> st.SearchStrategy[str]:
    """Values a user might plausibly give a field: its default, scaled or flipped."""
    if default in ("True", "False"):
        return st.sampled_from(["true", "false"])
    try:
        x = float(default)
    except ValueError:
        return st.just(default.replace("'", '"'))  # strings: the default, TOML-quoted
    if default.lstrip("-").isdigit():
        return st.sampled_from([0, 1, 2, int(x), int(x) + 1, 2 * int(x)]).map(str)
    factors = st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.0, 1.1, 2.0, 10.0])
    return factors.map(lambda f: repr(f * x) if x not in (0.0, float("inf")) else repr(f))


real_key = st.sampled_from([f for f in FIELDS if f not in PINNED])
plausible = real_key.flatmap(
    lambda k: st.tuples(st.just(k), near_default(DEFAULTS[k])).map(lambda kv: f"{kv[0]}={kv[1]}")
)
bad_key = st.one_of(
    st.sampled_from(SECTIONS),  # a section given a value
    st.sampled_from(FIELDS).map(lambda f: f + ".deeper"),  # a value used as a section
    st.sampled_from(SECTIONS).map(lambda s: s + ".nosuch_field"),
    st.sampled_from(["nosuch", "nosuch.section.x", "", ".", "..", "run..seed", " run.seed "]),
    text,
)
set_item = st.one_of(
    plausible,
    plausible,
    st.tuples(real_key, value).map(lambda kv: f"{kv[0]}={kv[1]}"),
    st.tuples(bad_key, value).map(lambda kv: f"{kv[0]}={kv[1]}"),
    text,  # no '=' at all, most of the time
)
option_value = st.one_of(st.sampled_from(SPECIAL), number)
#: (flag, value) of the CLI options; valid runs get --drones 0-3 and --duration 0.5-5 s.
cli_options = st.fixed_dictionaries(
    {
        "--drones": st.one_of(*[st.sampled_from(["0", "1", "2", "3"])] * 3, option_value),
        "--duration": st.one_of(*[st.sampled_from(["0.5", "1", "2.5", "5"])] * 3, option_value),
    },
    optional={
        "--seed": option_value,
        "--strategy": st.one_of(
            st.sampled_from(["bbsva", "random", "sweep", "greedy", "evap", "kn-repel"]), text
        ),
    },
)

clean_options = st.fixed_dictionaries(
    {
        "--drones": st.sampled_from(["0", "1", "2", "3"]),
        "--duration": st.sampled_from(["0.5", "1", "2.5", "5"]),
    }
)

SENTINEL = b"\x89MCAP0\r\n sentinel: an existing user file that must keep its bytes\n"


def call(argv: list[str]) -> tuple[int, str]:
    """``swarmcity ARGV`` in-process: (exit code, stderr). Any uncaught exception fails."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse: a bad option value is exit 2
            rc = exc.code if isinstance(exc.code, int) else 2
    return rc, err.getvalue()


def check_answer(rc: int, err: str, argv: list[str]) -> None:
    event(f"exit {rc}")  # --hypothesis-show-statistics shows how many examples ran to the end
    assert rc in (0, 2), (rc, argv, err[-2000:])
    assert "Traceback" not in err, (argv, err[-2000:])
    if rc == 2 and "usage:" not in err:
        assert "swarmcity: error: " in err, (argv, err[-2000:])


#: ``--out`` kinds: a new file, an existing log, a directory, an empty path, an unwritable place.
OUT_KINDS = ["new", "existing", "directory", "empty", "unwritable"]


@pytest.mark.slow
@FUZZ
@given(
    # half the examples only plausible values (so that many runs go to the end), half anything
    sets=st.one_of(st.lists(plausible, max_size=4), st.lists(set_item, max_size=4)),
    options=st.one_of(clean_options, cli_options),
    out_kind=st.sampled_from(OUT_KINDS),
)
def test_fuzz_run(sets: list[str], options: dict[str, str], out_kind: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        out = d / "run.mcap"
        beside = d / "beside.mcap"
        beside.write_bytes(SENTINEL)
        sentinel_at_out = out_kind == "existing"
        if sentinel_at_out:
            out.write_bytes(SENTINEL)
        out_arg = {"directory": str(d), "empty": "", "unwritable": "/proc/swarmcity/x.mcap"}.get(
            out_kind, str(out)
        )
        argv = ["run", str(SURVEILLANCE), "--no-progress", "--task", "surveillance"]
        argv += [f"--out={out_arg}"]
        for flag, v in options.items():
            argv.append(f"{flag}={v}")  # '=' form: values such as '-3' are not taken as flags
        for s in sets:
            argv.append(f"--set={s}")
        rc, err = call(argv)
        check_answer(rc, err, argv)
        assert beside.read_bytes() == SENTINEL, argv
        if rc != 0 and sentinel_at_out:
            assert out.read_bytes() == SENTINEL, (argv, err)
        if rc == 0 and out_kind in ("new", "existing"):
            from bridge.log.reader import LogReader

            reader = LogReader(out)
            try:
                end = reader.run_end
                assert end is not None and end.status == "completed", (argv, end)
            finally:
                reader.close()
        assert SURVEILLANCE.read_bytes() == SURVEILLANCE_BYTES


SURVEILLANCE_BYTES = SURVEILLANCE.read_bytes()


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fuzz") / "small.mcap"
    rc, err = call(
        ["run", str(SURVEILLANCE), "--no-progress", "--duration", "40", "--out", str(out)]
    )
    assert rc == 0, err
    return out


def corrupt(data: bytes, how: str, at: float, junk: bytes) -> bytes:
    """A damaged copy of a log: cut, overwritten with junk, emptied or replaced."""
    k = int(at * len(data))
    if how == "cut":
        return data[:k]
    if how == "flip":
        return data[:k] + junk + data[k + len(junk) :]
    if how == "empty":
        return b""
    if how == "junk":
        return junk
    return data


#: Damage to the log given to ``report``: none, cut short, emptied, junk in place of bytes at a
#: random offset, bytes flipped (``flip`` found a UnicodeDecodeError in the reader before the
#: damage-tolerant framing of bridge/log/scan.py).
DAMAGE = ["intact", "cut", "empty", "junk", "flip"]


@pytest.mark.slow
@FUZZ
@given(
    how=st.sampled_from(DAMAGE),
    at=st.floats(min_value=0.0, max_value=1.0),
    junk=st.binary(min_size=1, max_size=100),
    window=st.one_of(st.none(), option_value),
    flags=st.lists(st.sampled_from(["--json", "--no-age"]), unique=True),
)
def test_fuzz_report(
    small_log: Path, how: str, at: float, junk: bytes, window: str | None, flags: list[str]
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log.mcap"
        data = corrupt(small_log.read_bytes(), how, at, junk)
        log.write_bytes(data)
        argv = ["report", str(log), *flags]
        if window is not None:
            argv.append(f"--window={window}")
        rc, err = call(argv)
        check_answer(rc, err, [*argv, f"({how} at {at:.3f})"])
        assert log.read_bytes() == data  # report never writes to a log
