"""The digest of the project's source that keys every cache that outlives a process."""

from __future__ import annotations

from pathlib import Path

from swarmcity import provenance


def test_the_code_digest_follows_every_source_file(tmp_path: Path) -> None:
    for pkg in provenance.PACKAGES:
        (tmp_path / pkg / "sub").mkdir(parents=True)
        (tmp_path / pkg / "sub" / "m.py").write_text("x = 1\n")
    d0 = provenance.code_digest(tmp_path)
    (tmp_path / "analysis" / "sub" / "m.py").write_text("x = 2\n")
    d1 = provenance.code_digest(tmp_path)
    (tmp_path / "analysis" / "sub" / "notes.txt").write_text("not code")
    assert d0 != d1 and provenance.code_digest(tmp_path) == d1
    # a single file can be named too
    one = provenance.code_digest(tmp_path, ["analysis/sub/m.py"])
    assert (
        one
        == provenance.code_digest(tmp_path, ["analysis/sub/m.py"])
        != provenance.code_digest(tmp_path, ["swarmcity"])
    )
    (tmp_path / "analysis" / "sub" / "m.py").write_text("x = 3\n")
    assert provenance.code_digest(tmp_path, ["analysis/sub/m.py"]) != one
    assert provenance.code_digest() == provenance.code_digest()  # this checkout, stable
