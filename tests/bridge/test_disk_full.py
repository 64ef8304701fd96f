"""A disk that fills up while the log is written: one clear message, exit 2, and the partial log
kept and readable to its last complete chunk (issue 11). The full disk is a real one: a 400 kB
tmpfs mounted for the test (needs the right to mount, e.g. root in a container; skipped otherwise,
where the file-size-limit test of test_log_safety.py covers the same write path with EFBIG).
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.log.output import partial_path
from bridge.log.reader import LogReader

ROOT = Path(__file__).resolve().parents[2]
SURVEILLANCE = str(ROOT / "scenarios" / "surveillance.toml")
SIZE_BYTES = 400_000


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    cmd = ["mount", "-t", "tmpfs", "-o", f"size={SIZE_BYTES}", "tmpfs", str(mnt)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a small tmpfs here: {exc}")
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {proc.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def test_a_full_disk_ends_the_run_with_one_message_and_keeps_a_readable_log(
    small_disk: Path,
) -> None:
    out = small_disk / "run.mcap"
    cmd = [sys.executable, "-m", "bridge.cli", "run", SURVEILLANCE, "--duration", "36000",
           "--out", str(out), "--no-progress", "--set", "log.chunk_size_bytes=16384"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=ROOT)
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("swarmcity: error:")]
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    partial = partial_path(out)
    assert "No space left on device (ENOSPC)" in errors[0] and str(partial) in errors[0]
    m = re.search(r"readable up to simulated time t = ([0-9.]+) s", errors[0])
    assert m is not None and float(m.group(1)) > 0, errors[0]
    assert partial.is_file() and not out.exists()
    with pytest.warns(UserWarning), LogReader(partial) as log:  # truncated: said with a warning
        assert log.truncated
        states = list(log.read("/swarm/state"))
    assert states and abs(states[-1].t_s - float(m.group(1))) <= 1.0
