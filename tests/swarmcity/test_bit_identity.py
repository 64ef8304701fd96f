"""Results are bit-identical to the implementation before the speed-up work (commit b8869c2).

Each fixed scenario of ``_reference.py`` (300 s) hashes the true positions and modes at every
tick, the goal cells at every epoch, the maps, charges, velocities and every event at the end.
The digests below were recorded from the unmodified code; the fast paths and the full path
(``FAST_PATHS = False``) must both reproduce them.
"""

from __future__ import annotations

import pytest
from _reference import scenario

import swarmcity.swarm as swarm_mod

REFERENCE = {
    "city_traffic": "0670fddaeb2cb7a1c3adf0111029652e3484d7e31ab41ca718683c41001ebc3a",
    "city_small_mixed": "5a26d5dbcd8fdfe4860bebfce521b401cf752c95a7c0376c455410318753ce5a",
    "bbsva_A": "e0664714c672a39843a9a5525b08c28ce7e100146b3ca6d459335ff9e799a9d6",
    "bbsva_C": "5a3dde07cab4afbd004e823ead0aaf2f7684383ad3c3c80ae6266b8c8263376c",
    "random": "6b0aedff570543add4d6ff55fbbda461a17950202c9f839f0ad14832848a054b",
    "greedy": "f2ae48267709d5d4ff4d217aee92794d5b3c6e11fd72f5bf7a627b37ef251f2a",
    "evap": "b5e30e1c20f8347da04000a0a1d150c4f1116d503fc00ff4222f6134e6b61b0f",
    "kn-repel": "67bb61bb3ba5b6c3d35b6e5af38f8bc9312983a17ee3740ac7b5f63f22f2fe1f",
}


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_bit_identical_to_reference(name: str) -> None:
    assert scenario(name) == REFERENCE[name]


@pytest.mark.parametrize("name", ["city_traffic", "city_small_mixed"])
def test_full_path_bit_identical_to_reference(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(swarm_mod, "FAST_PATHS", False)
    assert scenario(name) == REFERENCE[name]
