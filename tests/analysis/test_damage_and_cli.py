"""Damaged logs and bad arguments: a warning and the rest, or a clear error (exit 2).

One short real plain-area run (no SUMO) with small chunks is made for the module and then cut,
bit-flipped and copied.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from analysis.loader import load_log
from analysis.report import compute_report
from analysis.summaries import log_summaries
from bridge.cli import main as cli_main
from bridge.log import LogReader
from bridge.log import scan as S
from bridge.log import topics as T
from swarmcity.errors import LogFormatError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dmg") / "surv.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / "surveillance.toml"),
            "--seed",
            "4",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "run.duration_s=90",
            "--set",
            "log.chunk_size_bytes=32768",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return out


def _chunks(path: Path) -> list[S.ChunkRef]:
    with LogReader(path) as r:
        return list(r._chunks)


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    try:
        code = cli_main(list(args))
    except SystemExit as exc:  # argparse errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_flipped_bytes_never_give_a_traceback(log: Path, tmp_path: Path) -> None:
    data = log.read_bytes()
    rng = np.random.default_rng(0)
    offsets = sorted(
        {*np.linspace(0, len(data) - 100, 30).astype(int).tolist(),
         *rng.integers(0, len(data) - 100, 20).tolist()}
    )  # fmt: skip
    outcomes = {"read": 0, "error": 0}
    for off in offsets:
        bad = bytearray(data)
        bad[off : off + 100] = bytes(b ^ 0xA5 for b in bad[off : off + 100])
        p = tmp_path / "flipped.mcap"
        p.write_bytes(bytes(bad))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                d = load_log(p)
            compute_report(d)
            outcomes["read"] += 1
        except LogFormatError as exc:
            assert str(p) in str(exc)
            outcomes["error"] += 1
    # most damage is local: the rest of the log is still analysed
    assert outcomes["read"] > outcomes["error"]


def test_a_damaged_chunk_is_skipped_and_reading_goes_on(log: Path, tmp_path: Path) -> None:
    chunks = _chunks(log)
    assert len(chunks) >= 5
    mid = chunks[len(chunks) // 2]
    data = bytearray(log.read_bytes())
    at = mid.offset + 200  # inside the compressed records of that chunk
    data[at : at + 50] = bytes(50)
    bad = tmp_path / "bad-chunk.mcap"
    bad.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match=r"damaged chunk \(t = [\d.]+-[\d.]+ s\) was skipped"):
        d = load_log(bad)
    good = load_log(log)
    # the instants after the damaged chunk are still there; those inside it are not
    assert d.t_s[-1] == good.t_s[-1]
    lost = (good.t_s * 1e9 >= mid.start_ns) & (good.t_s * 1e9 <= mid.end_ns)
    assert 0 < len(good.t_s) - len(d.t_s) <= lost.sum() + 1
    assert any("damaged chunk" in w for w in d.warnings)


def test_cut_logs_are_analysed_to_their_last_complete_chunk(log: Path, tmp_path: Path) -> None:
    data = log.read_bytes()
    chunks = _chunks(log)
    span_s = max(c.end_ns - c.start_ns for c in chunks) / 1e9 + 1.0
    seen = []
    for frac in np.arange(0.05, 1.0, 0.05):
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                with LogReader(cut) as r:
                    recovered = r.recovered_to_s
                    assert r.truncated
            except LogFormatError:
                continue  # cut before the metadata: nothing usable, a clear error
            rep = compute_report(load_log(cut))
        assert rep["run"]["status"] == "truncated" or frac > 0.9  # /run/end is near the end
        if recovered and rep["run"]["n_instants"]:
            assert rep["run"]["covered_to_s"] >= recovered - span_s
            seen.append(rep["run"]["covered_to_s"])
    assert len(seen) >= 10 and seen == sorted(seen)


def test_report_window_must_be_positive(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for w in ("0", "-5", "nan", "abc"):
        code, out, err = _cli(capsys, "report", str(log), "--window", w)
        assert code == 2 and "--window" in err and not out, (w, err)


def test_map_and_compare_check_out_before_computing(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _cli(capsys, "map", str(log), "--out", str(tmp_path / "x.xyz"))
    assert code == 2 and "unknown image format '.xyz'" in err and ".png" in err
    code, out, err = _cli(capsys, "map", str(log), "--out", "/proc/swarmcity/x.png")
    assert code == 2 and "/proc/swarmcity/x.png" in err and "Traceback" not in err
    code, out, err = _cli(capsys, "compare", str(log), "--out", "/proc/x.png")
    assert code == 2 and "--out" in err and not out


def test_compare_bad_keys_fail_before_printing(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SWARMCITY_CACHE", str(tmp_path / "cache"))
    code, out, err = _cli(capsys, "compare", str(log), "--metric", "bogus")
    assert code == 2 and not out and "eta_cars_final" in err
    code, out, err = _cli(capsys, "compare", str(log), "--by", "bogus")
    assert code == 2 and not out and "bogus" in err and "strategy" in err


def test_compare_leaves_out_duplicates_and_truncated_logs(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SWARMCITY_CACHE", str(tmp_path / "cache"))
    copy = tmp_path / "copy.mcap"
    shutil.copyfile(log, copy)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: int(log.stat().st_size * 0.7)])
    code, out, err = _cli(capsys, "compare", "--json", str(log), str(copy), str(cut))
    assert code == 0, err
    summ = json.loads(out)
    assert summ["bbsva"]["E_final"]["n"] == 1 and summ["bbsva"]["E_final"]["seeds"] == [4]
    assert "already has seed 4" in err and "truncated log" in err
    code, out, err = _cli(capsys, "compare", "--json", "--keep-all", str(log), str(copy), str(cut))
    assert code == 0 and json.loads(out)["bbsva"]["E_final"]["n"] == 3


def test_compare_cache_is_used_and_survives_damage(
    log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SWARMCITY_CACHE", str(tmp_path / "cache"))
    first = log_summaries([log], workers=1)
    again = log_summaries([log], workers=1)
    assert not first[0].cached and again[0].cached
    assert again[0].report == first[0].report
    files = list((tmp_path / "cache" / "analysis").glob("*.json"))
    assert len(files) == 1 and not list(files[0].parent.glob("*.tmp"))
    files[0].write_text("{ half a file")
    third = log_summaries([log], workers=1)
    assert not third[0].cached and third[0].report == first[0].report
    # a changed file (new mtime) is a new entry
    os.utime(log, ns=(log.stat().st_atime_ns, log.stat().st_mtime_ns + 10**9))
    assert not log_summaries([log], workers=1)[0].cached


def test_outputs_are_written_beside_and_renamed(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "age.png"
    png.write_bytes(b"old")
    ino = png.stat().st_ino
    code, _out, err = _cli(capsys, "map", str(log), "--out", str(png))
    assert code == 0, err
    assert png.stat().st_ino != ino and png.read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    with LogReader(log) as r:
        assert r.topics()[T.STATE] > 0
