"""Users' files: written beside, renamed when complete, with the permissions open() would give."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from swarmcity.files import replace_when_done


def test_a_new_file_gets_the_permissions_of_a_plain_open(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        with replace_when_done(tmp_path / "a.png") as fh:
            fh.write(b"png")
        (tmp_path / "plain").write_bytes(b"x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "a.png").stat().st_mode)
    assert mode == 0o640 == stat.S_IMODE((tmp_path / "plain").stat().st_mode)
    assert (tmp_path / "a.png").read_bytes() == b"png"


def test_a_failed_write_leaves_the_old_file_and_no_partial_one(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    out.write_bytes(b"good")
    with pytest.raises(RuntimeError), replace_when_done(out) as fh:
        fh.write(b"half")
        raise RuntimeError("drawing failed")
    assert out.read_bytes() == b"good"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.png"]
    with replace_when_done(out, "w") as fh:
        fh.write("new")
    assert out.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["map.png"]
