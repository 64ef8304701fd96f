"""Object-id coding and area selection of analysis.assemble, on rows worked out by hand."""

from __future__ import annotations

import numpy as np

from analysis.assemble import XY, Dets, _kind
from analysis.loader import _Frame
from swarmcity.grid import GridGeometry

# a 10 m x 10 m grid of 1 m cells; the area is its left half (x < 5 m)
GEO = GridGeometry((0.0, 0.0), 1.0, (10, 10))
AREA = np.zeros((10, 10), bool)
AREA[:5, :] = True


def _frame(t_s: float, ids: list[str], x_cm: list[int]) -> _Frame:
    return _Frame(t_s, ids, XY(x_cm, [100] * len(ids), 100.0), [], XY([], [], 100.0))


def _dets(t_s: float, kinds: list[str], ids: list[str], drones: list[int]) -> Dets:
    n = len(ids)
    return Dets(t_s, drones, kinds, ids, XY([1.0] * n, [2.0] * n))


def test_codes_in_order_of_first_appearance_with_repeated_rows() -> None:
    frames = [
        _frame(0.0, ["b", "a"], [100, 800]),  # a at x = 8 m: outside the area
        _frame(0.5, ["b", "a"], [150, 200]),  # the same ids as the row before
        _frame(1.0, ["c", "b"], [100, 100]),
        _frame(1.5, ["c", "b"], [100, 100]),
    ]
    dets = [
        _dets(0.0, [], [], []),
        _dets(0.5, ["car", "pedestrian", "car"], ["d", "p", "a"], [7, 7, 3]),
        _dets(1.0, [], [], []),
        _dets(1.5, ["car"], ["c"], [3]),
    ]
    k = _kind("car", frames, dets, AREA, GEO, {3: 0, 7: 1})
    # first appearance over truth 0, detections 0, truth 1, detections 1, ...: b a d c
    assert k.names == ("b", "a", "d", "c")
    assert [k.present.row(i).tolist() for i in range(4)] == [[0], [0, 1], [3, 0], [3, 0]]
    np.testing.assert_allclose(k.present_xy_m.row(1), [[1.5, 1.0], [2.0, 1.0]])
    assert [k.detected.row(i).tolist() for i in range(4)] == [[], [2, 1], [], [3]]
    assert k.detected_drone.values.tolist() == [1, 0, 0]
    # the pedestrian detection is the only one of its kind
    p = _kind("pedestrian", frames, dets, AREA, GEO, {3: 0, 7: 1})
    assert p.names == ("p",)
    assert p.present.values.tolist() == [] and p.detected.values.tolist() == [0]


def test_no_instant_at_all() -> None:
    k = _kind("car", [], [], AREA, GEO, {})
    assert k.names == () and k.present.n_rows == 0 and k.detected.n_rows == 0


def test_without_members_cuts_whole_members_only() -> None:
    import orjson

    from analysis.loader import _frame, _projected, without_members

    rec = {
        "t_s": 1.5,
        "veh_id": ['a,"veh_type":', "b"],  # the key's bytes inside a string (escaped there)
        "veh_x_cm": [1, 2],
        "veh_y_cm": [3, 4],
        "veh_type": ["x]", "y"],
        "veh_colour": [1, 2],
        "ped_id": ["p"],
        "ped_x_cm": [5],
        "ped_y_cm": [6],
    }
    data = orjson.dumps(rec)
    cut = orjson.loads(without_members(data, "veh_type", "ped_id"))
    assert cut == {k: v for k, v in rec.items() if k not in ("veh_type", "veh_colour")}
    # keys absent or out of order: unchanged
    assert without_members(data, "nope", "ped_id") == data
    assert without_members(data, "ped_id", "veh_type") == data
    # a record in another key order, where the cut would lose a needed member: parsed whole
    other = orjson.dumps({k: rec[k] for k in ("t_s", "veh_type", "veh_id", "ped_id")} | rec)
    assert _projected(other, (("veh_type", "ped_id"),), _frame).vehicle_ids == rec["veh_id"]
    assert _projected(data, (("veh_type", "ped_id"),), _frame) == _frame(rec)
