"""LiveSumo against real SUMO. libsumo allows one simulation per process, so every SUMO run
happens in its own subprocess (``run_py``) that prints one JSON line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[2]

PRELUDE = """
import json, numpy as np
from city.config import load_city_settings
from city.model import load_city
from bridge.traffic.live import LiveSumo
"""


def run_py(code: str, cache: Path, timeout_s: float = 900.0) -> dict:
    """Run ``code`` (after PRELUDE) in a fresh Python; return the dict it prints as JSON (the
    timeout only stops a hung SUMO: an hour takes ~1 min on an idle 2-core machine)."""
    env = {**os.environ, "SWARMCITY_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-c", PRELUDE + textwrap.dedent(code)],
        capture_output=True, text=True, timeout=timeout_s, env=env, cwd=ROOT, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


def test_one_hour_keeps_cars_queues_form_pedestrians_walk(cache: Path) -> None:
    out = run_py(
        """
        city = load_city(load_city_settings({}))
        src = LiveSumo(city, seed=7)
        counts, peds, tele, occ = [], [], 0, {}
        inside = True
        t = src.step_s
        n = 0
        while t <= 3600.0:
            f = src.advance(t)
            tele += f.teleports
            if n % 20 == 0 and t > 30:
                counts.append(f.n_vehicles)
                peds.append(f.n_persons)
                w, h = city.bbox_m
                xy = np.vstack([f.vehicle_xy_m, f.person_xy_m])
                inside &= bool(((xy >= -5) & (xy <= [w + 5, h + 5])).all())
                for k, v in src.lane_occupancy().items():
                    occ[k] = occ.get(k, 0.0) + v
            n += 1
            t = src.step_s * (n + 1)
        m = np.array(list(occ.values())) / len(counts)
        nox = float(f.vehicle_nox_mg_s.mean())
        src.close(); src.close()
        print(json.dumps(dict(cmin=min(counts), cmax=max(counts), pmin=min(peds), pmax=max(peds),
              tele=tele, occ_max=float(m.max()), occ_med=float(np.median(m)),
              occ_p95=float(np.percentile(m, 95)), inside=inside, nox=nox)))
        """,
        cache,
    )
    assert 145 <= out["cmin"] and out["cmax"] <= 155, out
    assert out["tele"] == 0, out
    assert out["occ_max"] > 5 * max(out["occ_med"], 1e-3) and out["occ_max"] > 0.1, out
    assert out["pmin"] > 50, out
    assert out["inside"] and out["nox"] > 0


def _pedestrians(cache: Path, date: str, time: str) -> dict:
    return run_py(
        f"""
        s = load_city_settings({{"pedestrians": {{"date": "{date}", "start_time": "{time}"}},
                                 "traffic": {{"cars": 20}}}})
        city = load_city(s)
        src = LiveSumo(city, seed=3)
        f = src.advance(60.0)
        first = f.person_xy_m.copy(); ids = f.person_ids
        f2 = src.advance(120.0)
        same = [i for i, p in enumerate(ids) if p in set(f2.person_ids)]
        idx2 = {{p: i for i, p in enumerate(f2.person_ids)}}
        moved = float(np.median([np.hypot(*(f2.person_xy_m[idx2[ids[i]]] - first[i]))
                                 for i in same])) if same else 0.0
        names = city.rasters.district_names
        gi = city.geometry.index_of(f2.person_xy_m)
        d = city.rasters.district.data[np.clip(gi[:, 0], 0, 399), np.clip(gi[:, 1], 0, 399)]
        frac = lambda n: float(np.mean(d == names.index(n)))
        src.close()
        print(json.dumps(dict(n=f2.n_persons, moved=moved, park=frac("park"))))
        """,
        cache,
    )


def test_pedestrian_counts_weekday_morning_vs_weekend_afternoon(cache: Path) -> None:
    wk = _pedestrians(cache, "2024-05-15", "08:30")  # Wednesday
    we = _pedestrians(cache, "2024-05-18", "15:00")  # Saturday
    assert wk["n"] > 100 and we["n"] > 1.25 * wk["n"], (wk, we)
    assert wk["moved"] > 20 and we["moved"] > 20, (wk, we)


def test_same_seed_same_positions_and_one_simulation_per_process(cache: Path) -> None:
    code = """
        city = load_city(load_city_settings({}))
        src = LiveSumo(city, seed=11)
        f = src.advance(120.0)
        try:
            LiveSumo(city, seed=1)
            guard = "no error"
        except Exception as exc:
            guard = type(exc).__name__ + ": " + str(exc)
        src.close(); src.close()
        print(json.dumps(dict(ids=list(f.vehicle_ids), xy=np.round(f.vehicle_xy_m, 6).tolist(),
                              guard=guard)))
    """
    a, b = run_py(code, cache), run_py(code, cache)
    assert a["ids"] == b["ids"] and a["xy"] == b["xy"]
    assert a["guard"].startswith("SimulationError") and "one process per run" in a["guard"]


def test_own_network_from_netgenerate(cache: Path, tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests" / "city"))
    from test_city import make_netgenerate_net

    net = make_netgenerate_net(tmp_path / "grid.net.xml")
    out = run_py(
        f"""
        city = load_city(load_city_settings({{"city": {{"net": "{net}"}},
                                             "traffic": {{"cars": 60}},
                                             "pedestrians": {{"model": "fixed", "count": 80}}}}))
        src = LiveSumo(city, seed=2)
        counts, tele = [], 0
        for k in range(1, 601):
            f = src.advance(k * 0.5)
            tele += f.teleports
            if k > 60 and k % 20 == 0:
                counts.append(f.n_vehicles)
        w, h = city.bbox_m
        ok = bool(((f.vehicle_xy_m >= -5) & (f.vehicle_xy_m <= [w + 5, h + 5])).all())
        src.close()
        print(json.dumps(dict(cmin=min(counts), cmax=max(counts), tele=tele, peds=f.n_persons,
                              inside=ok)))
        """,
        cache,
    )
    assert 55 <= out["cmin"] and out["cmax"] <= 65 and out["tele"] == 0, out
    assert out["peds"] > 40 and out["inside"], out


def test_teleporting_cars_are_not_in_the_frame(cache: Path) -> None:
    """Forced teleports (400 cars, --time-to-teleport 3 s): SUMO reports -2^30 for a teleporting
    car's subscribed position; such cars are left out of the frame (and counted), every car in
    the frame is on the map."""
    out = run_py(
        """
        city = load_city(load_city_settings({"traffic": {"cars": 400},
                                             "pedestrians": {"enabled": False}}))
        src = LiveSumo(city, seed=3, extra_args=("--time-to-teleport", "3"))
        ls = src._ls
        tele, raw_bad, inside, n = 0, 0, True, 0
        w, h = city.bbox_m
        for k in range(1, 241):
            f = src.advance(k * 0.5)
            tele += f.teleports
            res = ls.vehicle.getAllSubscriptionResults()
            raw_bad += sum(r[ls.VAR_POSITION][0] < -1e9 for r in res.values()
                           if ls.VAR_POSITION in r)
            inside &= bool(((f.vehicle_xy_m >= -5) & (f.vehicle_xy_m <= [w + 5, h + 5])).all())
            n += f.n_vehicles
        print(json.dumps(dict(tele=tele, raw_bad=int(raw_bad), dropped=src.invalid_positions,
                              inside=inside, n=n)))
        src.close()
        """,
        cache,
    )
    assert out["tele"] > 0 and out["raw_bad"] > 0, out  # the case really happened
    assert out["dropped"] == out["raw_bad"], out  # each invalid position left out, counted
    assert out["inside"] and out["n"] > 0, out


def test_failing_subscribe_skips_the_car_and_the_run_goes_on(cache: Path) -> None:
    """A vehicle call that fails (here subscribe, made to raise libsumo's TraCIException for
    every 5th car) skips that car and is counted; SUMO keeps running and the other cars are
    in the frames."""
    out = run_py(
        """
        import libsumo
        city = load_city(load_city_settings({"traffic": {"cars": 60},
                                             "pedestrians": {"enabled": False}}))
        src = LiveSumo(city, seed=4)

        class Vehicle:
            def __getattr__(self, name):
                return getattr(libsumo.vehicle, name)

            def subscribe(self, vid, variables):
                if int(vid[3:]) % 5 == 0:
                    raise libsumo.TraCIException(f"forced failure for {vid}")
                return libsumo.vehicle.subscribe(vid, variables)

        class Sumo:
            vehicle = Vehicle()

            def __getattr__(self, name):
                return getattr(libsumo, name)

        src._ls = Sumo()
        seen = set()
        for k in range(1, 401):
            f = src.advance(k * 0.5)
            seen.update(f.vehicle_ids)
        new = sorted(int(v[3:]) for v in seen if int(v[3:]) >= 60)
        print(json.dumps(dict(errors=src.object_errors, t=src.time_s, n=f.n_vehicles,
                              skipped_seen=[v for v in new if v % 5 == 0], new=len(new))))
        src.close()
        """,
        cache,
    )
    assert out["errors"] > 0 and out["t"] >= 200.0, out
    assert out["new"] > 0 and out["skipped_seen"] == [], out
    assert out["n"] > 30, out
