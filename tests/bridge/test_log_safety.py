"""Nothing recorded is lost, and no user file is destroyed (issue 11, the log-safety part).

Real parts: the runs are real ``swarmcity run`` processes (real SUMO through libsumo for the
traffic task, the plain-area surveillance task where no SUMO is needed), writing real MCAP files
that are read back. Killed and cut logs are analysed with the API of ``swarmcity report``; the
reference they are held to, the end time of the last complete chunk, is computed from the file
itself with the ``mcap`` stream reader (independently of :class:`bridge.log.LogReader`).
"""

from __future__ import annotations

import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk

from bridge.cli import main
from bridge.log import LogReader, LogWriter
from bridge.log import topics as T
from bridge.log.output import LogOutput, OutputBusyError, left_overs, partial_path
from swarmcity.errors import SwarmCityError

ROOT = Path(__file__).resolve().parents[2]
TRAFFIC = str(ROOT / "scenarios" / "traffic.toml")
SURVEILLANCE = str(ROOT / "scenarios" / "surveillance.toml")
CHUNK = ("--set", "log.chunk_size_bytes=16384")  # small chunks: many of them in a short run
SHORT_S = 60  # the finished traffic log
EPOCH_S = 0.5


# --- helpers ------------------------------------------------------------------------------------


def start(*args: str, fsize_bytes: int | None = None) -> subprocess.Popen[str]:
    """``swarmcity ARGS`` in a fresh process (one SUMO per process); optional file-size limit."""

    def limit() -> None:  # Python ignores SIGXFSZ: a write past the limit fails with EFBIG
        assert fsize_bytes is not None
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_bytes, fsize_bytes))

    return subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=limit if fsize_bytes is not None else None,
    )


def finish(proc: subprocess.Popen[str], timeout_s: float = 900) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, out, err


def wait_for_size(
    path: Path, size: int, proc: subprocess.Popen[str], timeout_s: float = 900
) -> None:
    """Until ``path`` holds ``size`` bytes (fails if the process ends first)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= size:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early ({proc.returncode}): {proc.stderr.read()}")  # type: ignore[union-attr]
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {size} bytes")


def last_complete_chunk(path: Path) -> tuple[float | None, float]:
    """(end time of the last complete, CRC-valid chunk, s or None; longest chunk span, s)."""
    end_ns: int | None = None
    span_ns = 0
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    breakup_chunk(rec, validate_crc=True)
                    end_ns = (
                        rec.message_end_time
                        if end_ns is None
                        else max(end_ns, rec.message_end_time)
                    )
                    span_ns = max(span_ns, rec.message_end_time - rec.message_start_time)
        except Exception:  # the record cut short: everything before it counts
            pass
    return (None if end_ns is None else end_ns / 1e9), span_ns / 1e9


def covered_to_s(path: Path, full: bool = True) -> float | None:
    """``covered_to_s`` of ``swarmcity report`` (its API), warnings silenced. ``full=False``
    stops after loading: the report's ``covered_to_s`` is the loaded log's ``t_end_s``."""
    from analysis.loader import load_log
    from analysis.report import compute_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = load_log(path)
        if not full:
            return d.t_end_s
        rep = compute_report(d, age=False)
    assert rep["run"]["covered_to_s"] == d.t_end_s
    return rep["run"]["covered_to_s"]


def assert_covers_last_chunk(path: Path, min_s: float = 5.0, full: bool = True) -> float:
    """The report of ``path`` covers the time up to its last complete chunk, to within one chunk
    (the longest chunk of the file, at least one epoch). Returns that chunk's end time, which
    must be at least ``min_s``."""
    ref_s, span_s = last_complete_chunk(path)
    assert ref_s is not None and ref_s >= min_s, f"{path}: no useful chunk ({ref_s})"
    got = covered_to_s(path, full)
    tol_s = max(span_s, EPOCH_S)
    assert got is not None and abs(got - ref_s) <= tol_s, (path, got, ref_s, tol_s)
    return ref_s


def run_main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """``swarmcity ARGS`` in this process (for runs refused before SUMO starts); (exit, stderr)."""
    code = main(list(args))
    return code, capsys.readouterr().err


def one_error(err: str) -> str:
    """The single ``swarmcity: error:`` line of ``err`` (and no traceback)."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("swarmcity: error:")]
    assert len(lines) == 1, err
    return lines[0]


# --- the writer on its own ---------------------------------------------------------------------


def _events(log: LogWriter, n: int) -> None:
    for k in range(n):
        log.write_event(T.Event(k * 0.5, "message", -1, {"k": k}))


def test_writer_writes_beside_out_and_replaces_it_only_when_finished(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"a good log of yesterday")
    with LogWriter(out) as log:
        _events(log, 20)
        assert log.partial_path == tmp_path / "run.partial.mcap" and log.partial_path.exists()
        assert out.read_bytes() == b"a good log of yesterday"  # never opened for writing
    assert not log.partial_path.exists() and log.final_path == out
    with LogReader(out) as r:
        assert not r.truncated and r.topics()[T.EVENTS] == 20 + 2
        assert r.run_end is not None and r.run_end.status == "completed"
    assert partial_path(tmp_path / "x") == tmp_path / "x.partial"


def test_writer_on_error_finishes_and_renames(tmp_path: Path) -> None:
    out = tmp_path / "err.mcap"
    with pytest.raises(ZeroDivisionError), LogWriter(out) as log:
        _events(log, 5)
        _ = 1 / 0
    with LogReader(out) as r:
        assert r.run_end is not None and r.run_end.status == "error"
        assert "ZeroDivisionError" in r.run_end.message
    assert not partial_path(out).exists()


def test_left_over_partial_is_moved_aside_never_deleted(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    left = partial_path(out)
    left.write_bytes(b"\x89MCAP0\r\n half a log of a killed run")
    before = left.read_bytes()
    with pytest.warns(UserWarning, match="did not finish; kept it as"), LogWriter(out) as log:
        _events(log, 3)
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run.partial-")]
    assert len(kept) == 1 and kept[0].read_bytes() == before
    assert re.fullmatch(r"run\.partial-\d{8}T\d{6}Z\.mcap", kept[0].name)
    assert left_overs(tmp_path) == kept  # what a sweep names at its end
    with LogReader(out) as r:
        assert r.topics()[T.EVENTS] == 5


def test_a_second_writer_of_the_same_out_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    first = LogOutput(out)
    first.acquire()
    with pytest.raises(OutputBusyError, match=r"run\.out \(--out\).*being written by another run"):
        LogOutput(out).acquire()
    first.abandon()  # nothing written: the empty partial goes, the lock with it
    assert not partial_path(out).exists()
    second = LogOutput(out)
    second.acquire()
    second.abandon()


# --- bad --out, refused before the first byte ---------------------------------------------------


def test_bad_out_is_refused_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    cases = {
        ("--set", "run.out="): "the path is empty",
        ("--out", "adir"): "adir is a directory",
        ("--out", "/proc/x.mcap"): "/proc/x.mcap",
        ("--out", "/dev/null"): "not a regular file",
        ("--out", "afile/x.mcap"): "afile is a file, not a directory",
    }
    for args, expected in cases.items():
        code, err = run_main(capsys, "run", SURVEILLANCE, "--duration", "5", "--no-progress", *args)
        line = one_error(err)
        assert code == 2 and "run.out (--out)" in line and expected in line, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]
    assert not Path("/proc/x.partial.mcap").exists()


# --- signals and a concurrent run (plain area: no SUMO needed) ----------------------------------


def _signal_from(module: str, function: str = "compile_") -> None:
    """Deliver SIGTERM to the writer's handler as if it arrived while ``module`` was running."""
    from bridge.log import writer

    code = f"def {function}():\n    handler(signal.SIGTERM, sys._getframe())\n"
    scope = {"__name__": module, "handler": writer._on_signal, "signal": signal, "sys": sys}
    exec(code, scope)
    scope[function]()


def test_a_signal_inside_numba_is_held_until_the_run_loop_checks() -> None:
    """A SIGTERM arriving while numba compiles (or in a ``__del__``, where an exception is
    swallowed) must not be thrown there: it is held and raised by the next check; a second one
    raises at once; outside such code it raises at once."""
    from bridge.log.writer import RunInterrupted, check_interrupt, interrupt_signals

    with interrupt_signals(enabled=False):
        _signal_from("numba.core.compiler")  # held: no exception here
        with pytest.raises(RunInterrupted, match="SIGTERM") as caught:
            check_interrupt()
        assert caught.value.exit_code == 143
    reached = []
    with pytest.raises(RunInterrupted), interrupt_signals(enabled=False):
        check_interrupt()  # a new block starts with nothing held
        _signal_from("llvmlite.binding.ffi", "__del__")
        reached.append("held")
        _signal_from("llvmlite.binding.ffi")  # the second signal does not wait
        reached.append("not raised")
    assert reached == ["held"]
    with interrupt_signals(enabled=False):
        _signal_from("mymodule", "__del__")  # any finaliser holds it too
        with pytest.raises(RunInterrupted):
            check_interrupt()
    with pytest.raises(RunInterrupted), interrupt_signals(enabled=False):
        _signal_from("bridge.cosim.sim", "_epoch")  # ordinary code: raised where it arrives
    with pytest.raises(RunInterrupted):  # held to the end of the block: raised on leaving it
        with interrupt_signals(enabled=False):
            _signal_from("numba.core.compiler")


def test_second_run_on_one_out_is_refused_and_sigterm_finishes_the_first(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    first = start(
        "run", SURVEILLANCE, "--duration", "36000", "--out", str(out), "--no-progress", *CHUNK
    )
    try:
        wait_for_size(partial_path(out), 60_000, first)
        second = start("run", SURVEILLANCE, "--duration", "5", "--out", str(out), "--no-progress")
        code, _, err = finish(second)
        line = one_error(err)
        assert code == 2 and "being written by another run" in line and str(out) in line, err
        assert first.poll() is None  # the first run goes on
        first.send_signal(signal.SIGTERM)
        code, _, err = finish(first)
    finally:
        first.kill()
    assert code == 143, err
    assert "Traceback" not in err and "interrupted (SIGTERM)" in err
    assert "the log is finished (status interrupted" in err and str(out) in err
    assert not partial_path(out).exists()
    with LogReader(out) as log:
        assert not log.truncated
        assert log.run_end is not None and log.run_end.status == "interrupted"
        assert "SIGTERM" in log.run_end.message and log.topics()[T.STATE] > 20


# --- real SUMO: killed, size-limited and cut logs -----------------------------------------------


def traffic_args(out: Path, duration_s: float, *extra: str) -> list[str]:
    return [
        "run", TRAFFIC, "--duration", f"{duration_s:g}", "--drones", "2", "--seed", "3",
        "--out", str(out), "--no-progress", *CHUNK, *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def traffic_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("safety") / "good.mcap"
    code, _, err = finish(start(*traffic_args(out, SHORT_S)))
    assert code == 0, err
    return out


KILL_AT_BYTES = (150_000, 300_000, 450_000)
FSIZE_BYTES = 250_000


@pytest.fixture(scope="module")
def broken_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, int, str]]:
    """Three live runs SIGKILLed at three sizes of their log, one stopped by a file-size limit,
    all started at once: {name: (partial log, exit code, stderr)}."""
    d = tmp_path_factory.mktemp("broken")
    procs = {f"kill{k}": (d / f"kill{k}.mcap", start(*traffic_args(d / f"kill{k}.mcap", 3600)))
             for k in range(len(KILL_AT_BYTES))}  # fmt: skip
    fs_out = d / "fsize.mcap"
    procs["fsize"] = (fs_out, start(*traffic_args(fs_out, 3600), fsize_bytes=FSIZE_BYTES))
    got: dict[str, tuple[Path, int, str]] = {}
    try:
        for k, size in enumerate(KILL_AT_BYTES):
            out, proc = procs[f"kill{k}"]
            wait_for_size(partial_path(out), size, proc)
            proc.send_signal(signal.SIGKILL)
            code, _, err = finish(proc)
            got[f"kill{k}"] = (partial_path(out), code, err)
        code, _, err = finish(procs["fsize"][1])
        got["fsize"] = (partial_path(fs_out), code, err)
    finally:
        for _, proc in procs.values():
            proc.kill()
    return got


@pytest.mark.sumo
def test_sigkilled_runs_are_analysed_to_their_last_complete_chunk(
    broken_runs: dict[str, tuple[Path, int, str]],
) -> None:
    ends = []
    for k in range(len(KILL_AT_BYTES)):
        partial, code, _ = broken_runs[f"kill{k}"]
        assert code == -signal.SIGKILL and partial.exists()
        assert not partial.with_name(partial.name.replace(".partial", "")).exists()
        ends.append(assert_covers_last_chunk(partial))
    assert ends == sorted(ends) and ends[0] < ends[-1]  # three different moments


@pytest.mark.sumo
def test_file_size_limit_ends_the_run_with_one_message_and_a_readable_log(
    broken_runs: dict[str, tuple[Path, int, str]],
) -> None:
    partial, code, err = broken_runs["fsize"]
    line = one_error(err)
    assert code == 2, err
    assert "File too large (EFBIG)" in line and str(partial) in line, line
    m = re.search(r"readable up to simulated time t = ([0-9.]+) s", line)
    assert m is not None, line
    assert partial.stat().st_size <= FSIZE_BYTES
    ref_s, _ = last_complete_chunk(partial)
    assert ref_s is not None and abs(float(m.group(1)) - ref_s) <= 0.05 + 1e-9
    assert not partial.with_name(partial.name.replace(".partial", "")).exists()
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "report", "--json", "--no-age", str(partial)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert '"covered_to_s"' in proc.stdout
    assert_covers_last_chunk(partial)


@pytest.mark.sumo
def test_cut_log_at_every_5_percent_is_analysed_to_its_last_complete_chunk(
    traffic_log: Path, tmp_path: Path
) -> None:
    data = traffic_log.read_bytes()
    n_covered = 0
    for pct in range(5, 100, 5):
        cut = tmp_path / f"cut{pct}.mcap"
        cut.write_bytes(data[: len(data) * pct // 100])
        ref_s, _ = last_complete_chunk(cut)
        if ref_s is None:  # cut inside the metadata and attachments: no chunk
            try:
                got = covered_to_s(cut, full=False)
            except SwarmCityError:
                continue  # a clear error, no traceback, is an answer too
            assert not got  # nothing to cover
            continue
        assert_covers_last_chunk(cut, min_s=0.0, full=pct == 60)  # one full report
        n_covered += 1
    assert n_covered >= 15  # all but the cuts inside the first 50 kB (metadata, attachments)


# --- real SUMO city: replays refused before the first byte --------------------------------------


@pytest.mark.sumo
def test_failing_replay_leaves_a_good_log_byte_identical(
    traffic_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = tmp_path / "good.mcap"
    shutil.copyfile(traffic_log, good)
    before = good.read_bytes()
    replay = ("--set", "run.traffic_source=replay")
    cases = [
        ((*replay, "--set", f"run.replay_log={tmp_path / 'god.mcap'}"), "log file not found"),
        ((*replay, "--set", f"run.replay_log={good}"), "are the same file"),
        ((*replay, "--set", f"run.replay_log={tmp_path}"), "is a directory"),
        ((*replay, "--set", f"run.replay_log={ROOT / 'README.md'}"), "not an MCAP file"),
    ]
    for args, expected in cases:
        code, err = run_main(capsys, *traffic_args(good, 30, *args))
        line = one_error(err)
        assert code == 2 and "run.replay_log" in line and expected in line, err
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.mcap"]


@pytest.mark.sumo
def test_replay_shorter_than_the_run_is_refused(
    traffic_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.mcap"
    code, err = run_main(
        capsys, *traffic_args(out, 2 * SHORT_S), "--set", "run.traffic_source=replay",
        "--set", f"run.replay_log={traffic_log}",
    )  # fmt: skip
    line = one_error(err)
    assert code == 2 and "run.replay_log" in line, err
    assert f"records traffic up to t = {SHORT_S - EPOCH_S:g} s only" in line
    assert f"run.duration_s = {2 * SHORT_S:g} s" in line and f"--duration {SHORT_S:g}" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sumo
def test_replay_recorded_on_another_network_is_refused(
    traffic_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with LogReader(traffic_log) as log:
        assert log.city.net_digest  # recorded by the run
    out = tmp_path / "r.mcap"
    out.write_bytes(b"keep me")
    code, err = run_main(
        capsys, *traffic_args(out, 30), "--set", "run.traffic_source=replay",
        "--set", f"run.replay_log={traffic_log}", "--set", "city.size_m=600",
    )  # fmt: skip
    line = one_error(err)
    assert code == 2 and "run.replay_log" in line and "another network" in line, err
    assert "network digest" in line and "city box" in line
    assert out.read_bytes() == b"keep me" and sorted(os.listdir(tmp_path)) == ["r.mcap"]


@pytest.mark.sumo
def test_next_run_keeps_a_killed_runs_partial_log(
    traffic_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.mcap"
    left = partial_path(out)
    data = traffic_log.read_bytes()
    left.write_bytes(data[: len(data) * 6 // 10])  # what a killed run leaves
    code, err = run_main(
        capsys, "run", SURVEILLANCE, "--duration", "5", "--out", str(out), "--no-progress"
    )
    assert code == 0, err
    m = re.search(r"kept it as (\S+\.mcap)", err)
    assert m is not None and "did not finish" in err, err
    kept = Path(m.group(1))
    assert kept.parent == tmp_path and kept.read_bytes() == data[: len(data) * 6 // 10]
    assert not left.exists()
    with LogReader(out) as log:
        assert log.run_end is not None and log.run_end.status == "completed"
    assert_covers_last_chunk(kept)
