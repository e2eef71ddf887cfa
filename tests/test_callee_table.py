"""The generated loops call the plant step and the design model by address (flexarm.simulation._callee_table)."""

import re

import numpy as np
import pytest

import flexarm
from flexarm.simulation import _callee_table as ct
from flexarm.simulation import _kernels as sk
from flexarm.simulation import _loopgen
from flexarm.simulation.loop import (LOOP_ARGUMENTS, compiled_loop_for, loop_arguments, loop_is_cached, prepare,
                                     run_compiled)


@pytest.fixture(scope="module")
def setup():
    # the paper's ADRC-NPD on the default arm: a composition with the design model, precompiled by the session
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    ctrl = flexarm.controllers.from_paper("adrc-npd", arm)
    return prepare(arm, ctrl, flexarm.trajectories.Maneuver(final=[0.4, 0.3], speed=[20.0, 20.0]), duration=0.05)


def test_a_loop_whose_callees_are_not_registered_raises_and_runs_once_they_are(setup):
    """A loop loaded from numba's cache in a process that has not entered its callees (the table empty) raises a
    RuntimeError naming the callee instead of calling address 0, before its first plant step; registering them
    (what compiled_loop_for does) makes it run, with the same numbers as before."""
    status, step, x_before, xd_before = run_compiled(setup)
    assert status == 0 and step == setup.arg("ipar")[0]
    loop = compiled_loop_for(setup)
    saved = ct._TABLE.copy(), dict(ct._ROWS), set(_loopgen._REGISTERED)
    try:
        ct._TABLE[:] = 0
        ct._ROWS.clear()
        _loopgen._REGISTERED.clear()
        # asking whether the loop is cached (before the first-run notice) enters, compiles and loads nothing
        assert loop_is_cached(setup) and not ct._ROWS and not ct._TABLE.any()
        args = loop_arguments(setup)
        with pytest.raises(RuntimeError, match=r"compiled (advance_k|design_model_k)\w* for this loop's argument "
                                               r"types is not registered"):
            loop(*args)
        # the loop stopped before its first plant step: the plant state is the initial one
        assert np.array_equal(args[LOOP_ARGUMENTS.index("x")], setup.arg("x"))
        _loopgen.register_callees(setup)
        assert ct.registered(sk.advance_k, _arg_types(setup, "plant"))
        assert ct.registered(sk.design_model_k, _arg_types(setup, "design"))
        status, step, x_after, xd_after = run_compiled(setup)
        assert status == 0 and np.array_equal(x_after, x_before) and np.array_equal(xd_after, xd_before)
    finally:
        ct._TABLE[:] = saved[0]
        ct._ROWS.clear()
        ct._ROWS.update(saved[1])
        _loopgen._REGISTERED.clear()
        _loopgen._REGISTERED.update(saved[2])


def _arg_types(setup, which):
    import numba

    kernel, args = _loopgen._callee_args(setup, which)
    return tuple(numba.typeof(a) for a in args)


def test_keys_tell_kernels_and_argument_types_apart(setup):
    plant, design = _arg_types(setup, "plant"), _arg_types(setup, "design")
    keys = {ct.callee_key(sk.advance_k, plant), ct.callee_key(sk.design_model_k, design),
            ct.callee_key(sk.design_model_k, plant), ct.callee_key(sk.advance_k, plant[:-1] + (plant[0],))}
    assert len(keys) == 4 and 0 not in keys and all(0 < k < 2 ** 63 for k in keys)
    assert ct.callee_key(sk.advance_k, plant) == ct.callee_key(sk.advance_k, tuple(plant))  # a pure function of both
    # entering a kernel again reuses its row
    rows = dict(ct._ROWS)
    assert ct.register(sk.advance_k, plant) == ct.callee_key(sk.advance_k, plant) and ct._ROWS == rows


def test_the_loop_s_machine_code_holds_no_copy_of_the_plant_step(setup):
    """The point of the table: the loop's compiled library defines only the loop (and its C wrapper), no linked
    copy of the plant step or the design model (each of which LLVM would optimise and emit again per loop)."""
    loop = compiled_loop_for(setup)
    run_compiled(setup)
    lib = loop.overloads[loop.signatures[0]].library
    module = lib._final_module
    if not any(not f.is_declaration for f in module.functions):  # loaded from numba's cache: its module for linking
        module = lib._shared_module
    names = [f.name for f in module.functions if not f.is_declaration]
    assert any("closed_loop_" in name for name in names), names[:5]
    assert not [n for n in names if re.search(r"(advance_k|design_model_k|mass_bias_k)", n)], names
