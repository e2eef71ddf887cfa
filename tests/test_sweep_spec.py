"""Sweep specs: validation errors, grid and Monte Carlo expansion, case ids (no simulation)."""

import itertools
import math
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from flexarm.sweep import SweepSpec, build_spec, load_spec, parse_values

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "specs"


def spec(**sections):
    return SweepSpec.from_dict(sections)


# ---------------------------------------------------------------------------
# value lists
# ---------------------------------------------------------------------------
def test_parse_values_ranges_and_lists():
    assert parse_values("x", "1:50:50") == list(np.linspace(1, 50, 50))
    assert parse_values("x", "0:1:3") == [0.0, 0.5, 1.0]
    assert parse_values("x", "5:5:1") == [5.0]
    assert parse_values("x", "0,8.25,16.5,24.75") == [0, 8.25, 16.5, 24.75]
    assert parse_values("x", "pd,adrc-npd") == ["pd", "adrc-npd"]
    assert parse_values("x", [1, 2]) == [1, 2]
    assert parse_values("x", 3.0) == [3.0]
    for bad in ("1:2", "a:2:3", "1:2:0", "1:2:2.5", "1:1:3", "1,,2", []):
        with pytest.raises(ValueError, match=r"x = .* is not allowed: must be"):
            parse_values("x", bad)


# ---------------------------------------------------------------------------
# validation: key, value and what is allowed in every message
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("sections, pattern", [
    ({"grd": {}}, r"unknown key grd = \{\}: allowed keys are arm, controller"),
    ({"plant": {"payload": -1.0}}, r"plant\.payload = -1\.0 is not allowed: must be a finite number >= 0"),
    ({"plant": {"pay_load": 1.0}}, r"unknown key plant\.pay_load = 1\.0: allowed keys are .*payload"),
    ({"grid": {"speed": "1:50"}}, r"grid\.speed = '1:50' is not allowed: must be 'start:stop:count'"),
    ({"grid": {"speed": "fast"}}, r"grid\.speed\[0\] = 'fast' is not allowed: must be a finite number > 0"),
    ({"grid": {"speed": [2.0, -1.0]}}, r"grid\.speed\[1\] = -1\.0 is not allowed: must be a finite number > 0"),
    ({"grid": {"speed": [2.0, 2.0]}}, r"grid\.speed\[1\] = 2\.0 is not allowed: must be a value not already"),
    ({"grid": {"controller": ["pd", "lqr"]}}, r"grid\.controller\[1\] = 'lqr' is not allowed: must be one of 'pd'"),
    ({"controller": {"name": "adrc"}}, r"controller\.name = 'adrc' is not allowed: must be one of 'pd', 'adrc-pd'"),
    ({"controller": {"eso_omega": 20.0}}, r"unknown key controller\.eso_omega = 20\.0: allowed keys are .*eso_omega0"),
    ({"controller": {"alpha_p": 1.5}}, r"controller\.alpha_p = 1\.5 is not allowed: must be a number in \(0, 1\]"),
    ({"controller": {"fast": "no"}}, r"controller\.fast = 'no' is not allowed: must be true or false"),
    ({"controller": {"lqr_Q": [1.0, 2.0]}}, r"controller\.lqr_Q = \[1\.0, 2\.0\] is not allowed: must be a list of 8"),
    ({"controller": {"pd": {"kpp": 1.0}}}, r"unknown key controller\.pd\.kpp = 1\.0"),
    ({"grid": {"lqr_Q": [1.0]}}, r"unknown key grid\.lqr_Q = \[1\.0\]: allowed keys are"),
    ({"simulation": {"dt": 0.05}}, r"simulation\.dt = 0\.05 is not allowed: must be a time step in \(0, 0\.01\] s"),
    ({"simulation": {"duration": 0.30001}}, r"simulation\.duration = 0\.30001 is not allowed: must be a positive whole"),
    ({"simulation": {"control_every": 1.5}}, r"simulation\.control_every = 1\.5 is not allowed: must be an integer >= 1"),
    ({"arm": {"case": "liu2019"}}, r"arm\.case = 'liu2019' is not allowed: must be one of 'liu2018'"),
    ({"arm": {"file": "nope.toml"}}, r"arm\.file = 'nope\.toml' is not allowed: must be an existing arm TOML file"),
    ({"trajectory": {"final": [1.0]}}, r"trajectory\.final = \[1\.0\] is not allowed: must be a list of 2 numbers"),
    ({"trajectory": {"type": "step"}}, r"trajectory\.type = 'step' is not allowed: must be 'maneuver'"),
    ({"montecarlo": {"draws": 10}}, r"montecarlo\.draws = 10 needs at least one distribution"),
    ({"montecarlo": {"draws": 0, "payload": {"dist": "uniform", "low": 0, "high": 1}}},
     r"montecarlo\.draws = 0 is not allowed: must be an integer >= 1"),
    ({"montecarlo": {"draws": 5, "payload": {"dist": "gamma", "k": 1}}},
     r"montecarlo\.payload\.dist = 'gamma' is not allowed: must be one of 'uniform', 'normal', 'lognormal'"),
    ({"montecarlo": {"draws": 5, "payload": {"dist": "uniform", "low": 2.0, "high": 1.0}}},
     r"montecarlo\.payload\.high = 1\.0 is not allowed: must be > low = 2\.0"),
    ({"montecarlo": {"draws": 5, "payload": {"dist": "normal", "mean": 1.0}}},
     r"montecarlo\.payload: missing key 'std' of the normal distribution"),
    ({"montecarlo": {"draws": 5, "modes": {"dist": "normal", "mean": 1.0, "std": 1.0}}},
     r"unknown key montecarlo\.modes = .*: allowed keys are .*draws.*payload"),
    ({"montecarlo": {"draws": 5, "seed": -1, "payload": {"dist": "normal", "mean": 1.0, "std": 1.0}}},
     r"montecarlo\.seed = -1 is not allowed: must be an integer >= 0"),
    ({"output": {"metrics": ["overshoot", "ise"]}}, r"output\.metrics\[1\] = 'ise' is not allowed: must be one of"),
    ({"output": {"variables": ["q"]}}, r"output\.variables\[0\] = 'q' is not allowed: must be one of theta"),
    ({"output": {"decimation": 0}}, r"output\.decimation = 0 is not allowed: must be an integer >= 1"),
    ({"execution": {"workers": 0}}, r"execution\.workers = 0 is not allowed: must be an integer >= 1"),
    ({"plant": {"payload": 1.0}, "grid": {"payload": [0.0, 1.0]}}, r"payload is fixed in \[plant\] and varied in \[grid\]"),
    ({"grid": {"payload": [0.0]}, "montecarlo": {"draws": 2, "payload": {"dist": "normal", "mean": 1, "std": 1}}},
     r"payload is both swept in \[grid\] and drawn in \[montecarlo\]"),
    ({"grid": {"speed": [1.0], "speed_1": [2.0]}}, r"speed and speed_1 both set"),
])
def test_invalid_specs_name_key_value_and_allowed(sections, pattern):
    with pytest.raises(ValueError, match=pattern):
        spec(**sections)


def test_load_spec_errors(tmp_path):
    with pytest.raises(ValueError, match=r"SPEC = .*missing\.toml' is not allowed: must be an existing \.toml file"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\nspeed = 1")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_spec(bad)


def test_arm_file_relative_to_spec(tmp_path):
    import flexarm
    from flexarm.io import save_arm

    save_arm(flexarm.cases.liu2018(), tmp_path / "arm.toml")
    (tmp_path / "s.toml").write_text('[arm]\nfile = "arm.toml"\n[grid]\nspeed = [2.0, 3.0]\n')
    s = load_spec(tmp_path / "s.toml")
    assert s.arm == flexarm.cases.liu2018().to_dict()
    assert s.n_cases == 2


def test_example_specs_load():
    files = sorted(EXAMPLES.glob("*.toml"))
    assert files, "examples/specs/*.toml missing"
    for f in files:
        s = load_spec(f)
        assert s.n_cases >= 1


# ---------------------------------------------------------------------------
# expansion
# ---------------------------------------------------------------------------
def test_grid_expansion_order_and_count():
    s = spec(grid={"speed": "1:3:3", "controller": ["pd", "adrc-npd"], "payload": [0.0, 24.75],
                   "eso_omega0": [10.0, 20.0]})
    assert s.n_cases == 3 * 2 * 2 * 2 == len(list(s.iter_cases()))
    # controller settings vary slowest: consecutive cases share a controller
    assert list(s.grid) == ["controller", "eso_omega0", "payload", "speed"]
    cases = list(s.iter_cases())
    assert [c.params["controller"] for c in cases[:8]] == ["pd"] * 8
    assert cases[0].params == {"controller": "pd", "eso_omega0": 10.0, "payload": 0.0, "speed": 1.0}
    assert len({c.case_id for c in cases}) == len(cases)
    assert [c.index for c in cases] == list(range(len(cases)))
    assert [c.case_id for c in s.iter_cases(start=5)] == [c.case_id for c in cases[5:]]
    assert s.swept == ["controller", "eso_omega0", "payload", "speed"]


def test_cli_builder_equals_toml(tmp_path):
    a = build_spec(case="liu2018", controller="pd,adrc-pd,adrc-npd", speed="1:50:50", payload="0,8.25,16.5,24.75",
                   duration=8)
    (tmp_path / "s.toml").write_text(
        '[arm]\ncase = "liu2018"\n[simulation]\nduration = 8.0\n'
        '[grid]\ncontroller = ["pd", "adrc-pd", "adrc-npd"]\nspeed = "1:50:50"\npayload = [0, 8.25, 16.5, 24.75]\n')
    b = load_spec(tmp_path / "s.toml")
    assert a.n_cases == b.n_cases == 600
    assert [c.case_id for c in a.iter_cases()] == [c.case_id for c in b.iter_cases()]
    # command-line options override the file
    c = build_spec(tmp_path / "s.toml", speed="2,3", duration=4.0)
    assert c.grid["speed"] == (2.0, 3.0) and c.simulation["duration"] == 4.0 and c.n_cases == 24


def test_case_ids_stable_and_sensitive():
    base = dict(grid={"speed": [2.0, 4.0], "payload": [0.0, 24.75]})
    ids = [c.case_id for c in spec(**base).iter_cases()]
    assert ids == [c.case_id for c in spec(**base).iter_cases()]
    assert all(len(i) == 16 and int(i, 16) >= 0 for i in ids)
    # extending an axis keeps the ids of the existing cases
    ext = [c.case_id for c in spec(grid={"speed": [2.0, 4.0, 8.0], "payload": [0.0, 24.75]}).iter_cases()]
    assert set(ids) < set(ext)
    # a fixed setting that changes the numbers changes every id
    other = [c.case_id for c in spec(**base, simulation={"duration": 4.0}).iter_cases()]
    assert not set(ids) & set(other)
    other = [c.case_id for c in spec(**base, controller={"eso_omega0": 30.0}).iter_cases()]
    assert not set(ids) & set(other)
    # output settings do not
    same = [c.case_id for c in spec(**base, output={"metrics": ["overshoot"]}).iter_cases()]
    assert same == ids


def test_lazy_expansion_of_a_million_cases():
    s = spec(grid={"speed": "1:50:1000", "payload": "0:30:100", "eso_omega0": "10:40:10"})
    assert s.n_cases == 1_000_000
    tracemalloc.start()
    t0 = time.perf_counter()
    first = list(itertools.islice(s.iter_cases(), 1000))
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(first) == 1000 and elapsed < 2.0
    assert peak < 5_000_000  # far below a million case dicts
    mc = spec(grid={"speed": "1:50:1000"}, montecarlo={"draws": 1000, "payload": {"dist": "uniform", "low": 0, "high": 1}})
    assert mc.n_cases == 1_000_000
    assert next(iter(mc.iter_cases())).params["draw"] == 0


# ---------------------------------------------------------------------------
# Monte Carlo
# ---------------------------------------------------------------------------
MC = {"draws": 400, "seed": 7,
      "payload": {"dist": "uniform", "low": 0.0, "high": 30.0},
      "ei_scale": {"dist": "normal", "mean": 1.0, "std": 0.05},
      "rho_scale": {"dist": "lognormal", "median": 1.0, "sigma": 0.1}}


def draws_of(s):
    return [(c.params["payload"], c.params["ei_scale"], c.params["rho_scale"]) for c in s.iter_cases()]


def test_monte_carlo_reproducible_from_the_seed():
    a = spec(grid={"speed": [2.0]}, montecarlo=MC)
    b = spec(grid={"speed": [2.0]}, montecarlo=dict(MC))
    assert draws_of(a) == draws_of(b)
    assert [c.case_id for c in a.iter_cases()] == [c.case_id for c in b.iter_cases()]
    c = spec(grid={"speed": [2.0]}, montecarlo={**MC, "seed": 8})
    assert draws_of(c) != draws_of(a)
    first = next(iter(a.iter_cases())).params
    assert first["seed"] == 7 and first["draw"] == 0
    # more draws extend the sequence; the draws do not depend on the grid
    more = spec(grid={"speed": [2.0]}, montecarlo={**MC, "draws": 500})
    assert draws_of(more)[:400] == draws_of(a)
    grid = spec(grid={"speed": [2.0, 5.0]}, montecarlo=MC)
    g = draws_of(grid)
    assert g[:400] == draws_of(a) and g[400:] == draws_of(a)
    assert grid.n_cases == 800 and grid.swept == ["controller", "speed", "ei_scale", "payload", "rho_scale"]


def test_monte_carlo_distributions():
    d = np.array(draws_of(spec(montecarlo={**MC, "draws": 4000})))
    pay, ei, rho = d.T
    assert 0.0 <= pay.min() and pay.max() <= 30.0 and abs(pay.mean() - 15.0) < 0.6
    assert abs(ei.mean() - 1.0) < 0.005 and abs(ei.std() - 0.05) < 0.005
    assert rho.min() > 0 and abs(np.median(np.log(rho))) < 0.01 and abs(np.log(rho).std() - 0.1) < 0.01


def test_columns():
    s = spec(grid={"speed": [2.0], "modes": [2, 3]}, montecarlo={"draws": 2, "payload": MC["payload"]},
             output={"metrics": ["rms_error", "overshoot"], "timeseries": True})
    cols = s.column_types()
    assert list(cols)[:8] == ["case_id", "controller", "modes", "speed", "payload", "seed", "draw", "status"]
    assert cols["modes"] == "int64" and cols["speed"] == "float64" and cols["draw"] == "int64"
    assert [c for c in cols if c.startswith(("overshoot", "rms_error"))] == \
        ["overshoot_1", "overshoot_2", "rms_error_1", "rms_error_2"]
    assert "timeseries" in cols and cols["controller"] == "string"
    assert math.prod(len(v) for v in s.grid.values()) * 2 == s.n_cases


def test_to_dict_round_trip():
    s = spec(arm={"case": "liu2018"}, plant={"ei_scale": 0.9}, controller={"eso_omega0": 25.0, "pd": {"fast": False}},
             grid={"controller": ["pd", "adrc-npd"], "speed": "1:5:3"}, simulation={"duration": 2.0},
             montecarlo={"draws": 3, "seed": 5, "payload": {"dist": "uniform", "low": 0.0, "high": 2.0}},
             output={"timeseries": True, "decimation": 4})
    again = SweepSpec.from_dict(s.to_dict())
    assert [c.case_id for c in again.iter_cases()] == [c.case_id for c in s.iter_cases()]
    assert again.store_identity() == s.store_identity()
