"""docs/guide.md "Your own strategy": the example runs end to end from a scratch folder.

The ``# my_strategy.py`` block is taken from the guide as written, saved in a temporary folder,
and flown with ``swarmcity run scenarios/surveillance.toml --strategy <tmp>/my_strategy.py:Class
--duration 60`` (the plain area: no SUMO); the log must record the strategy string and decisions.
A missing class is exit 2 with a message and no log.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from bridge.log import LogReader
from bridge.log import topics as T

ROOT = Path(__file__).resolve().parents[2]


def _guide_example() -> tuple[str, str]:
    text = (ROOT / "docs" / "guide.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    src = next(b for b in blocks if b.startswith("# my_strategy.py\n"))
    cls = re.search(r"^class (\w+)\(", src, flags=re.M)
    assert cls is not None
    assert len(src.splitlines()) < 40
    return src, cls.group(1)


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", *args],
        cwd=cwd, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_guide_strategy_runs_and_is_logged(tmp_path: Path) -> None:
    src, cls = _guide_example()
    (tmp_path / "my_strategy.py").write_text(src)
    spec = f"{tmp_path}/my_strategy.py:{cls}"
    out = tmp_path / "own.mcap"
    scenario = str(ROOT / "scenarios" / "surveillance.toml")
    proc = _run(scenario, "--strategy", spec, "--duration", "60", "--no-progress",
                "--out", str(out), cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with LogReader(out) as log:
        assert log.run.strategy == spec
        decisions = list(log.read(T.DECISIONS))
    assert len(decisions) > 10
    assert all(len(d.value) == len(d.candidates) for d in decisions)  # its values are logged

    missing = _run(scenario, "--strategy", f"{tmp_path}/my_strategy.py:Nope", "--duration",
                   "60", "--out", str(tmp_path / "never.mcap"), cwd=tmp_path)  # fmt: skip
    assert missing.returncode == 2
    assert "has no 'Nope'" in missing.stderr + missing.stdout
    assert "Traceback" not in missing.stderr
    assert not (tmp_path / "never.mcap").exists()
