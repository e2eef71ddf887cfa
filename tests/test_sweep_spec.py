"""Sweep specs: validation errors, grid and Monte Carlo expansion, case ids (no simulation)."""

import itertools
import math
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from flexarm.experiments.sweep import SweepSpec, build_spec, load_spec, parse_values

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
    ({"grd": {}}, r"unknown key grd = \{\}: allowed keys are actuators, arm, controller"),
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
    from flexarm.model.io import save_arm

    save_arm(flexarm.cases.liu2018(), tmp_path / "arm.toml")
    (tmp_path / "s.toml").write_text('[arm]\nfile = "arm.toml"\n[grid]\nspeed = [2.0, 3.0]\n')
    s = load_spec(tmp_path / "s.toml")
    assert s.arm == flexarm.cases.liu2018().to_dict()
    assert s.n_cases == 2


def test_example_specs_load():
    # tune_*.toml are tuning specs of flexarm tune (tests/test_tune.py loads them)
    files = sorted(f for f in EXAMPLES.glob("*.toml") if not f.name.startswith("tune_"))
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


# ---------------------------------------------------------------------------
# sensors and actuators (issue 6)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("sections, pattern", [
    ({"sensors": {"delay": -1}}, r"sensors\.delay = -1 is not allowed: must be an integer >= 0"),
    ({"sensors": {"delay": 1.5}}, r"sensors\.delay = 1\.5 is not allowed: must be an integer >= 0"),
    ({"sensors": {"encoder_counts": 2}},
     r"sensors\.encoder_counts = 2 is not allowed: must be an integer >= 4 \(counts per revolution\), or 0"),
    ({"sensors": {"angle_noise": -1e-3}}, r"sensors\.angle_noise = -0\.001 is not allowed: must be a finite number >= 0"),
    ({"sensors": {"deflection_noise": "high"}},
     r"sensors\.deflection_noise = 'high' is not allowed: must be a finite number >= 0"),
    ({"sensors": {"seed": -2}}, r"sensors\.seed = -2 is not allowed: must be an integer >= 0"),
    ({"sensors": {"noise": 1e-3}}, r"unknown key sensors\.noise = 0\.001: allowed keys are .*angle_noise.*seed"),
    ({"sensors": 3}, r"sensors = 3 is not allowed: must be a table \[sensors\]"),
    ({"actuators": {"torque_limit": 0.0}},
     r"actuators\.torque_limit = 0\.0 is not allowed: must be a number > 0, or inf for no limit"),
    ({"actuators": {"torque_rate_limit": [1.0, 2.0, 3.0]}},
     r"actuators\.torque_rate_limit = \[1\.0, 2\.0, 3\.0\] is not allowed: must be a number or a list of 2"),
    ({"actuators": {"torque_limit": [100.0, -1.0]}},
     r"actuators\.torque_limit\[1\] = -1\.0 is not allowed: must be a finite number > 0"),
    ({"actuators": {"torque_limt": 1.0}}, r"unknown key actuators\.torque_limt = 1\.0: allowed keys are torque_limit"),
    ({"grid": {"torque_limit": [100.0, 0.0]}},
     r"grid\.torque_limit\[1\] = 0\.0 is not allowed: must be a number > 0, or inf"),
    ({"grid": {"encoder_counts": [1024, 3]}}, r"grid\.encoder_counts\[1\] = 3 is not allowed: must be an integer >= 4"),
    ({"grid": {"delay": "0:1:3"}}, r"grid\.delay\[1\] = 0\.5 is not allowed: must be an integer >= 0"),
    ({"grid": {"angle_noise": [0.0, -1.0]}}, r"grid\.angle_noise\[1\] = -1\.0 is not allowed: must be a finite number >= 0"),
    ({"grid": {"eso_input": ["applied", "measured"]}},
     r"grid\.eso_input\[1\] = 'measured' is not allowed: must be one of 'applied', 'commanded'"),
    ({"sensors": {"delay": 1}, "grid": {"delay": [0, 2]}}, r"delay is fixed in \[sensors\] and varied in \[grid\]"),
    ({"sensors": {"seed": 1}, "grid": {"noise_seed": [0, 2]}},
     r"noise_seed is fixed in \[sensors\] \(as seed\) and varied in \[grid\]"),
    ({"actuators": {"torque_limit": 10.0}, "montecarlo": {"draws": 2, "torque_limit": {"dist": "uniform", "low": 5, "high": 9}}},
     r"torque_limit is fixed in \[actuators\] and varied in \[montecarlo\]"),
    ({"montecarlo": {"draws": 5, "angle_noise": {"dist": "uniform", "low": 0.0, "high": 1e-3}}},
     r"unknown key montecarlo\.angle_noise = .*: allowed keys are .*torque_limit"),
])
def test_invalid_sensor_and_actuator_settings_name_the_key(sections, pattern):
    with pytest.raises(ValueError, match=pattern):
        spec(**sections)


def test_delay_grid_of_whole_floats_is_accepted():
    # "0:4:5" is numpy.linspace: whole-number floats are accepted for integer settings
    assert spec(grid={"delay": "0:4:5"}).grid["delay"] == (0, 1, 2, 3, 4)


# The ids below were computed before [sensors] / [actuators] existed (flexarm before issue 6).  They
# change only if the liu2018 case data or the defaults of the spec change -- and then old stores of
# these specs could not be resumed anyway.
OLD_SPECS = {
    # (the arm named: the default case was liu2018 then)
    "grid": (dict(arm={"case": "liu2018"}, grid={"controller": ["pd", "adrc-npd"], "speed": [2.0, 4.0], "payload": [0.0, 24.75],
                        "modes": [2, 3]}),
             ["bb464b72b9fb4561", "09fa527e5f269354", "65b325c197617ab6", "8730043562ef5d3f"]),
    "mc": (dict(arm={"case": "liu2018"}, plant={"ei_scale": 0.9}, controller={"eso_omega0": 25.0, "pd": {"fast": False}},
                simulation={"duration": 2.0},
                montecarlo={"draws": 3, "seed": 5, "payload": {"dist": "uniform", "low": 0.0, "high": 2.0}}),
           ["29cf919b503312a3", "fc5ebe6401d73709", "fe0be63fe2c47ea6"]),
}


@pytest.mark.parametrize("name", list(OLD_SPECS))
def test_specs_without_the_new_tables_keep_their_case_ids(name):
    import hashlib
    import json

    sections, ids = OLD_SPECS[name]
    s = spec(**sections)
    got = [c.case_id for c in itertools.islice(s.iter_cases(), len(ids))]
    assert got == ids
    # the formula of the ids, independently of the case data: BLAKE2 of the five fixed sections, then of the params
    ident = {k: getattr(s, k) for k in ("arm", "plant", "controller", "trajectory", "simulation")}
    assert s.identity() == ident and s.store_identity()["swept"] == s.swept
    dump = lambda o: json.dumps(o, sort_keys=True, separators=(",", ":"), allow_nan=False)  # noqa: E731
    base = hashlib.blake2b(dump(ident).encode(), digest_size=16).hexdigest()
    first = next(iter(s.iter_cases()))
    assert first.case_id == hashlib.blake2b((base + dump(first.params)).encode(), digest_size=8).hexdigest()
    # settings at their "off" values are the same experiment: same ids, same store identity
    off = spec(**sections, sensors={"delay": 0, "angle_noise": 0.0, "encoder_counts": 0},
               actuators={"torque_limit": math.inf})
    assert [c.case_id for c in itertools.islice(off.iter_cases(), len(ids))] == ids
    assert off.store_identity() == s.store_identity()
    # no new columns either (the "off" settings written out are shown, as any given setting)
    assert s.realism_columns() == {} and not {"noise_seed", "delay", "angle_noise"} & set(s.column_types())
    assert list(off.realism_columns()) == ["encoder_counts", "angle_noise", "delay", "noise_seed", "torque_limit"]


def test_example_spec_ids_unchanged():
    s = load_spec(EXAMPLES / "liu2018_speeds.toml")
    assert [c.case_id for c in itertools.islice(s.iter_cases(), 3)] == \
        ["c2bb98f3c3fe9ed9", "9adb2bacf0ba91f9", "76fee65498968c4c"]


def test_sensor_and_actuator_settings_enter_the_ids():
    base = dict(grid={"controller": ["pd", "adrc-npd"], "speed": [2.0, 4.0]})
    ids = {c.case_id for c in spec(**base).iter_cases()}
    variants = [dict(sensors={"delay": 1}), dict(sensors={"angle_noise": 1e-4}), dict(sensors={"encoder_counts": 4096}),
                dict(sensors={"seed": 0}), dict(actuators={"torque_limit": 100.0}),
                dict(actuators={"torque_limit": [100.0, 50.0]}), dict(actuators={"torque_rate_limit": 1e4})]
    seen = set(ids)
    for v in variants:
        other = {c.case_id for c in spec(**base, **v).iter_cases()}
        assert len(other) == 4 and not other & seen, v
        seen |= other
    # as grid axes: every value its own ids; extending the axis keeps the existing ones
    g = {c.case_id for c in spec(grid={**base["grid"], "torque_limit": [math.inf, 100.0]}).iter_cases()}
    g3 = {c.case_id for c in spec(grid={**base["grid"], "torque_limit": [math.inf, 100.0, 50.0]}).iter_cases()}
    assert len(g) == 8 and g < g3 and not g & seen


def test_sensor_and_actuator_columns_and_round_trip():
    s = spec(sensors={"angle_noise": 1e-4, "delay": 2, "encoder_counts": 4096},
             actuators={"torque_limit": [300.0, 100.0], "torque_rate_limit": 1e4},
             grid={"controller": ["pd", "adrc-npd"], "deflection_noise": [0.0, 1e-4], "modes": [2, 3]})
    cols = s.column_types()
    assert list(cols)[:12] == ["case_id", "controller", "modes", "deflection_noise", "encoder_counts", "angle_noise",
                               "delay", "noise_seed", "torque_limit_1", "torque_limit_2", "torque_rate_limit", "status"]
    assert cols["delay"] == cols["encoder_counts"] == cols["noise_seed"] == "int64"
    assert cols["torque_limit_1"] == cols["deflection_noise"] == "float64"
    again = SweepSpec.from_dict(s.to_dict())
    assert again.to_dict()["sensors"] == {"encoder_counts": 4096, "angle_noise": 1e-4, "delay": 2}
    assert [c.case_id for c in again.iter_cases()] == [c.case_id for c in s.iter_cases()]
    assert again.store_identity() == s.store_identity()
    # a torque limit of inf on the grid is "no limit" and hashes fine
    t = spec(grid={"torque_limit": "inf,100"})
    assert t.grid["torque_limit"] == (math.inf, 100.0) and len({c.case_id for c in t.iter_cases()}) == 2
    assert SweepSpec.from_dict(t.to_dict()).base_key == t.base_key


def test_noise_seeds_differ_between_draws_and_grid_points():
    from flexarm.experiments.sweep import noise_seed

    mc = {"draws": 50, "seed": 4, "payload": {"dist": "uniform", "low": 0.0, "high": 1.0}}
    s = spec(sensors={"angle_noise": 1e-4}, grid={"controller": ["pd", "adrc-npd"], "delay": [0, 1]}, montecarlo=mc)
    seeds = {}
    for c in s.iter_cases():
        seeds.setdefault((c.params["delay"], c.params["draw"]), set()).add(noise_seed(c.params, s.sensors))
    # the two controllers of a grid point and draw share one seed ...
    assert all(len(v) == 1 for v in seeds.values())
    # ... every (grid point, draw) has its own
    flat = [next(iter(v)) for v in seeds.values()]
    assert len(set(flat)) == len(flat) == 100 and all(0 <= x < 2 ** 63 for x in flat)
    # reproducible: a rebuilt spec gives the same seeds
    again = spec(sensors={"angle_noise": 1e-4}, grid={"controller": ["pd", "adrc-npd"], "delay": [0, 1]}, montecarlo=mc)
    assert [noise_seed(c.params, again.sensors) for c in again.iter_cases()] == \
        [noise_seed(c.params, s.sensors) for c in s.iter_cases()]
    # a fixed seed or a seed axis wins
    fixed = spec(sensors={"angle_noise": 1e-4, "seed": 11}, montecarlo=mc)
    assert {noise_seed(c.params, fixed.sensors) for c in fixed.iter_cases()} == {11}
    axis = spec(sensors={"angle_noise": 1e-4}, grid={"noise_seed": "0:4:5"})
    assert [noise_seed(c.params, axis.sensors) for c in axis.iter_cases()] == [0, 1, 2, 3, 4]


def test_cli_builder_sensor_and_actuator_axes_equal_toml(tmp_path):
    a = build_spec(controller="pd,adrc-npd", angle_noise="0,1e-4", deflection_noise="1e-4", encoder_counts="0,4096",
                   delay="0:2:3", torque_limit="inf,200", torque_rate_limit="1e4", plant_modes="2,3,4")
    (tmp_path / "s.toml").write_text(
        '[grid]\ncontroller = ["pd", "adrc-npd"]\nangle_noise = [0, 1e-4]\ndeflection_noise = [1e-4]\n'
        'encoder_counts = [0, 4096]\ndelay = [0, 1, 2]\ntorque_limit = [inf, 200]\ntorque_rate_limit = [1e4]\n'
        'modes = [2, 3, 4]\n')
    b = load_spec(tmp_path / "s.toml")
    assert a.n_cases == b.n_cases == 2 * 2 * 2 * 3 * 2 * 3
    assert [c.case_id for c in a.iter_cases()] == [c.case_id for c in b.iter_cases()]
    # an option replaces the file's fixed value
    (tmp_path / "f.toml").write_text('[sensors]\ndelay = 3\nangle_noise = 1e-3\n[actuators]\ntorque_limit = [9.0, 8.0]\n')
    c = build_spec(tmp_path / "f.toml", delay="1,2", torque_limit="50")
    assert c.sensors == {"angle_noise": 1e-3} and c.actuators == {} and c.grid["delay"] == (1, 2)
    assert c.grid["torque_limit"] == (50.0,)


def test_the_documented_spec_example_loads(tmp_path):
    # docs/sweeps.md shows every table at once; it must be a valid spec
    import pathlib
    import re

    from flexarm.experiments.sweep import load_spec

    doc = (pathlib.Path(__file__).parents[1] / "docs" / "sweeps.md").read_text()
    block = re.findall(r"```toml\n(.*?)```", doc, re.S)[0]
    path = tmp_path / "doc.toml"
    path.write_text(block)
    spec = load_spec(path)
    assert spec.n_cases == 3 * 50 * 4 * 100


@pytest.mark.parametrize("controller, key, maximum", [
    ("adrc-npd", "eso_extended_states", "control.parts.MAX_EXTENDED_STATES"),
    ("adrc-bw", "extended_states", "control.parts.MAX_EXTENDED_STATES"),
    ("adrc-npd", "lqr_schedule", "control.composite.MAX_SCHEDULE_POINTS"),
    ("zv+adrc-pd", "shaper_schedule_points", "control.input_shaping.MAX_SCHEDULE_POINTS"),
])
def test_spec_bounds_are_the_builders_bounds(controller, key, maximum):
    # a value the controller's builder refuses is refused when the spec is read, not in a worker mid-sweep;
    # the largest value it accepts is accepted by the spec too
    import importlib

    import flexarm

    module, name = maximum.rsplit(".", 1)
    top = getattr(importlib.import_module(f"flexarm.{module}"), name)
    with pytest.raises(ValueError, match=rf"{key}\[0\] = {top + 1} is out of range.*{top}\]"):
        build_spec(grid={"controller": [controller], key: [top + 1]})
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    with pytest.raises(ValueError, match=key):  # the builder's own bound is the same one
        flexarm.controllers.build(controller, arm, **{key: top + 1})
    assert build_spec(grid={"controller": [controller], key: [top]}).n_cases == 1
