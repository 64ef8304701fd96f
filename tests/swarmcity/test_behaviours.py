"""Behaviour scorers (spec §3.2)."""

from __future__ import annotations

import numpy as np

from swarmcity.behaviours import far_field_offsets, minmax


def test_minmax() -> None:
    x = np.array([[1.0, 3.0, 2.0, 9.0]])
    v = np.array([[True, True, True, False]])
    np.testing.assert_allclose(minmax(x, v), [[0.0, 1.0, 0.5, 0.0]])
    np.testing.assert_allclose(minmax(np.ones((1, 4)), np.ones((1, 4), bool)), 0.5)


def test_far_field_offsets_exclude_n8() -> None:
    off = far_field_offsets(48.0, 16.0)
    assert len(off) > 0 and np.all(np.abs(off).max(axis=1) > 1)
    assert np.all(np.hypot(*(off * 16.0).T) <= 48.0 + 1e-9)
