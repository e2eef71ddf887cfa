"""Mutation run: plant known bugs in a copy of the tree, one at a time, and record which tests catch each.

Not part of the test suite (it takes tens of minutes: every mutation of a compiled kernel recompiles numba's
cache from cold).  Run from the repository root::

    python tests/mutation/run_mutations.py                   # every mutation, its mapped test files
    python tests/mutation/run_mutations.py --list            # the mutations and their test files
    python tests/mutation/run_mutations.py --check           # only check that every snippet is still found
    python tests/mutation/run_mutations.py --only rk4-stage-3-drops-a-term,fal-linear-zone-inverted
    python tests/mutation/run_mutations.py --baseline        # also run each test set on the unmutated copy
    python tests/mutation/run_mutations.py --markdown table.md
    python tests/mutation/run_mutations.py --jsonl mut.jsonl   # one JSON row per mutation as it finishes
    python tests/mutation/run_mutations.py --table-from mut.jsonl --markdown table.md   # table of such rows
    python tests/mutation/run_mutations.py --keep ...   # then --template DIR/template reuses its warm copy

Each mutation is ``(name, file, exact source snippet, replacement, description, test files or ``file::test`` ids)``.  For each one a
fresh copy of the tree is made in a temporary directory (sources, tests, docs, examples; no ``.git``), the
snippet is replaced (it must occur exactly once: otherwise the run stops with ``snippet not found: <name>`` or
``snippet not unique: <name>``, so a moved line is noticed, never silently skipped), and ``pytest`` runs the
mapped test files with ``PYTHONPATH`` on the copy's ``src`` (the copy's ``tests`` are today's, so a test added
after a ``--template`` copy was made counts).  The mapped files are the ones that exercise the mutated code, and
no more: a mutated compiled kernel makes every closed-loop test recompile its loop, minutes on a shared machine,
so the closed-loop files are mapped only where the bug lives in the loop.  numba's cache of the copy starts cold when the
mutated file holds compiled code (numba does not notice a changed callee), and otherwise from a copy of the
unmutated tree's cache, warmed once at the start (pure-Python mutations do not change any compiled code).  The
session's ahead-of-time compilation of the simulator is switched off (``FLEXARM_TEST_PRECOMPILE=0``) so a
mutation compiles only the loops its tests use; the one test that asserts that precompilation is deselected.

The failures are read from pytest's JUnit XML; a mutation is *caught* by a test function when any of its
parametrisations fails or errors.  The table lists, per mutation, the distinct test functions that caught it;
the goal (issue 16) is at least two for every mutation.  Exit status 0 when every mutation is caught by at
least ``--min-caught`` (default 2) test functions, 1 otherwise, 2 on a missing snippet.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COPY_DIRS = ("src", "tests", "docs", "examples", "scripts", "benchmarks", ".ci")
COPY_FILES = ("README.md", "pyproject.toml")
# tests that assert what the session's precompilation (conftest) left behind: not meaningful with it off
DESELECT = ("tests/test_simulation.py::test_compile_simulator_inputs_and_warm_cache",)


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str  # relative to src/flexarm
    old: str
    new: str
    description: str
    tests: tuple


# groups of test files (a mutation lists the groups and files it is run against)
MODEL = ("tests/test_arm.py", "tests/test_dynamics_kernels.py", "tests/test_timescale.py")
# the compiled dynamics against the NumPy reference and physics, no closed loop (a cold numba cache compiles
# the loops of every composition a closed-loop test uses: minutes each on a shared machine)
MODEL_K = ("tests/test_arm.py", "tests/test_dynamics_kernels.py")
MODES = ("tests/test_modes.py", "tests/test_arm.py", "tests/test_fe_validation.py")
CONTROL = ("tests/test_control_td.py", "tests/test_control_eso.py", "tests/test_control_feedback.py",
           "tests/test_control_kernels.py")
LOOP = ("tests/test_simulation.py", "tests/test_contract.py")
HARDWARE = ("tests/test_sensing.py", "tests/test_actuation.py")
LINEAR = ("tests/test_linear_analysis.py",)

M = Mutation
MUTATIONS: tuple[Mutation, ...] = (
    # ------------------------------------------------------------------ model: kernels, reference, modes, rotors, boundaries
    M("coriolis-sign-generic", "model/_kernels.py",
      "bx = c0i * gxi - dal2 * c1e - 2.0 * dal * vdq",
      "bx = c0i * gxi - dal2 * c1e + 2.0 * dal * vdq",
      "Coriolis term 2 dalpha (v . dq) with the wrong sign in the generic assembly (mode counts other than 2x2, 3x3)",
      MODEL_K),
    M("centrifugal-dropped-specialised", "model/_kernels.py",
      'by = let(f"by{i}", _sum(_mul(c0i, gyi), ("-", _mul(dal2, vq))))',
      'by = let(f"by{i}", _mul(c0i, gyi))',
      "centrifugal term dalpha^2 (v . q) dropped from the generated straight-line code (2x2 and 3x3 modes)",
      MODEL_K),
    M("rotor-coupling-wrong", "model/_kernels.py",
      "grot = jrot[i] * (gear[i] - 1.0)  # rotor",
      "grot = jrot[i] * gear[i]  # rotor",
      "rotor-carrier coupling J_m (N - 1) written J_m N in the generic assembly",
      MODEL_K + ("tests/test_fe_validation.py",)),
    M("gravity-sign", "model/_kernels.py",
      "    gx = -gravity[0]\n    gy = -gravity[1]\n    nograv",
      "    gx = gravity[0]\n    gy = gravity[1]\n    nograv",
      "gravity as a downward base acceleration (instead of the fictitious upward one) in the generic assembly",
      MODEL_K),
    M("stiffness-loop-off-by-one", "model/_kernels.py",
      "            for c in range(n, N):\n                s += stiff[o + j, c] * x[c]",
      "            for c in range(n + 1, N):\n                s += stiff[o + j, c] * x[c]",
      "elastic force K q in the generic assembly: the loop over modal coordinates starts one late (first mode's"
      " stiffness column dropped)",
      MODEL_K),
    M("stiffness-wrong-link-rigidity", "model/arm.py",
      'stiff[o:o + m, o:o + m] = link.rigidity * g["int_dd_dd"]',
      'stiff[o:o + m, o:o + m] = self.links[-1].rigidity * g["int_dd_dd"]',
      "modal stiffness EI int phi'' phi'' of every link built with the last link's rigidity EI",
      MODES + ("tests/test_cases.py",)),
    M("reference-rotor-row", "model/_reference.py",
      "rotor[i] += arm.gear_ratio[i]",
      "rotor[i] += arm.gear_ratio[i] - 1.0",
      "the NumPy reference's rotor row r_i = b_(i-1) + N e_i off by one e_i",
      MODEL_K),
    M("modes-shear-condition-sign", "model/modes.py",
      "out[:, 3] = np.stack([1.0 + mx, ex * (-1.0 + mx), s + mx * c, -c + mx * s], axis=-1)",
      "out[:, 3] = np.stack([1.0 + mx, ex * (-1.0 + mx), s - mx * c, -c + mx * s], axis=-1)",
      "sign slip in one entry of the tip-mass (shear) row of the clamped-mass boundary matrix",
      MODES),
    M("modal-integral-drops-s", "model/modes.py",
      '"int_s_phi": phi @ (w * s),',
      '"int_s_phi": phi @ w,',
      "modal integral of s phi computed as that of phi (dropped factor s)",
      ("tests/test_modes.py", "tests/test_arm.py")),
    M("carried-drops-rod-inertia", "model/arm.py",
      "                    inertia += lk.density * ((dist + lk.length) ** 3 - dist**3) / 3.0\n",
      "",
      "'carried' boundary: the outboard links' rod inertia about the tip left out (issue 16's planted bug)",
      MODES),
    M("carried-rotor-reflected", "model/arm.py",
      "inertia += self.hub_inertia[k] + self.rotor_inertia[k] + lk.tip_inertia",
      "inertia += self.hub_inertia[k] + self.rotor_inertia[k] * self.gear_ratio[k] ** 2 + lk.tip_inertia",
      "'carried' boundary: a locked outboard joint's rotor counted with J_m N^2 instead of J_m",
      MODES),
    M("damping-factor-two", "model/arm.py",
      "damping[o:o + m] = 2.0 * self.damping_ratio * modes.frequencies",
      "damping[o:o + m] = self.damping_ratio * modes.frequencies",
      "modal damping zeta omega m instead of 2 zeta omega m",
      ("tests/test_arm.py", "tests/test_dynamics_kernels.py", "tests/test_timescale.py")),
    # ------------------------------------------------------------------ time scales
    M("mu-from-locked-frequencies", "model/timescale.py",
      'return float(arm.natural_frequencies(theta, joints="free")[0])',
      'return float(arm.natural_frequencies(theta, joints="locked")[0])',
      "mu (Eq. 2) from the locked-joint instead of the free-joint frequencies",
      ("tests/test_timescale.py", "tests/test_cases.py")),
    M("fast-subsystem-drops-Nqq", "model/timescale.py",
      "A[nq:, :nq] = -blocks.N_qq @ Kt",
      "A[nq:, :nq] = -Kt",
      "fast subsystem A_f with K~ instead of N_qq K~",
      ("tests/test_timescale.py",) + LINEAR),
    M("slow-manifold-drops-Hq", "model/_kernels.py",
      "        s = H[n + j]\n",
      "        s = 0.0\n",
      "slow manifold (Eq. 7) without H_q,s (gravity, centrifugal) in the kernel shared by timescale and the fast law",
      ("tests/test_timescale.py", "tests/test_control_kernels.py")),
    M("blc-never-applied", "control/_kernels.py",
      "    if flags[0] == 1:\n        if not quasi_static_deflection_k",
      "    if flags[0] == 2:\n        if not quasi_static_deflection_k",
      "the compiled fast law never applies the boundary-layer correction",
      ("tests/test_timescale.py",) + LINEAR),
    M("blc-sign-flipped", "control/_kernels.py",
      "(q_m[j] - qs[j])",
      "(q_m[j] + qs[j])",
      "fast LQR regulates q + q_s instead of q - q_s: the boundary-layer correction of Eq. (15) with the wrong sign",
      ("tests/test_timescale.py", "tests/test_linear_analysis.py")),
    # ------------------------------------------------------------------ control parts
    M("lqr-gain-sign", "control/composite.py",
      "return np.linalg.solve(R, B.T @ P)",
      "return -np.linalg.solve(R, B.T @ P)",
      "the paper's printed K = -R^-1 B^T P taken literally with tau_f = -K x_f",
      ("tests/test_controllers.py",) + LINEAR),
    M("td-fhan-linear-zone-sign", "control/_kernels.py",
      "    return -r * a / d\n",
      "    return r * a / d\n",
      "fhan's linear zone with the wrong sign (compiled TD)",
      ("tests/test_control_td.py", "tests/test_control_kernels.py")),
    M("td-step-uses-new-x1", "control/_kernels.py",
      "state[1] = x2 + h * fhan_k(x1 - u, x2, r, h0)",
      "state[1] = x2 + h * fhan_k(state[0] - u, x2, r, h0)",
      "TD step: x2 updated from the new x1(k+1) instead of the old x1(k)",
      ("tests/test_control_td.py", "tests/test_control_kernels.py")),
    M("eso-gains-not-binomial", "control/eso.py",
      "math.comb(n, k) * w0**k",
      "n * w0**k",
      "ESO gains n w0^k instead of the binomial coefficients of (s + w0)^n",
      ("tests/test_control_eso.py", "tests/test_control_kernels.py")),
    M("eso-zoh-innovation-from-prior", "control/_kernels.py",
      "innov = y - work[0]",
      "innov = y - xhat[0]",
      "ZOH current ESO corrects with y - xhat_1(k-1) instead of y - xbar_1 (the prediction)",
      ("tests/test_control_eso.py", "tests/test_control_kernels.py")),
    M("fal-linear-zone-inverted", "control/_kernels.py",
      "return x / delta ** (1.0 - alpha)",
      "return x * delta ** (1.0 - alpha)",
      "fal's linear zone x delta^(1-alpha) instead of x / delta^(1-alpha) (compiled)",
      ("tests/test_control_feedback.py", "tests/test_control_kernels.py")),
    M("npd-linear-slope-inverted", "analysis/linearization.py",
      "kp = kp * np.array(controller.delta_p) ** (np.array(controller.alpha_p) - 1.0)",
      "kp = kp * np.array(controller.delta_p) ** (1.0 - np.array(controller.alpha_p))",
      "linearised NPD law: fal'(0) = delta^(1-alpha) instead of delta^(alpha-1)",
      LINEAR + ("tests/test_contract.py::test_numerical_linearisation_of_the_sampled_loop_equals_the_analytic_one",)),
    M("decoupling-diagonal-only", "control/_kernels.py",
      "            s += M[i, j] * v[j]\n",
      "            s += M[i, j] * v[j] * (1.0 if i == j else 0.0)\n",
      "decoupling tau_s = M_tt v with the off-diagonal inertia dropped (compiled)",
      ("tests/test_control_kernels.py", "tests/test_linear_analysis.py")),
    M("pd-gains-kd-wrong", "control/feedback.py",
      "return p1 * p2, p1 + p2",
      "return p1 * p2, p1 * p2",
      "PD gains from poles: kd = p1 p2 instead of p1 + p2 (Eq. 14)",
      ("tests/test_control_feedback.py", "tests/test_controllers.py")),
    M("pd-baseline-gain-not-scaled", "control/composite.py",
      "tuple(np.array(kp) * Mdiag)",
      "tuple(np.array(kp))",
      "PD baseline's torque gain K_P not scaled by the joint inertia",
      ("tests/test_controllers.py",) + LINEAR),
    # ------------------------------------------------------------------ simulation loop, sensors, actuators
    M("rk4-stage-3-drops-a-term", "model/_kernels.py",
      "xs[r] = x_state[r] + h2 * (xd_state[r] + h2 * a1[r])",
      "xs[r] = x_state[r] + h2 * xd_state[r]",
      "RK4 (the generated plant step): the third stage's position without the h/2 a1 velocity correction",
      ("tests/test_simulation.py", "tests/test_simulation_kernels.py")),
    M("rk4-weights-permuted", "model/_kernels.py",
      "xd_state[r] += h6 * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])",
      "xd_state[r] += h6 * (a1[r] + 2.0 * a2[r] + a3[r] + 2.0 * a4[r])",
      "RK4 velocity update (the generated plant step) with the stage weights 1-2-1-2 instead of 1-2-2-1 (still "
      "consistent: first order only)",
      ("tests/test_simulation.py", "tests/test_simulation_kernels.py")),
    M("callee-table-scan-stops-early", "simulation/_callee_table.py",
      'with builder.if_then(builder.icmp_unsigned("==", k, ir.Constant(i64, 0))):\n                        loop.do_break()',
      'with builder.if_then(builder.icmp_unsigned("!=", k, ir.Constant(i64, key))):\n                        loop.do_break()',
      "the generated loop's look-up of a callee's address stops at the first row that is not its own instead of the "
      "first free one (a kernel entered after another is never found)",
      ("tests/test_callee_table.py", "tests/test_simulation.py")),
    M("control-every-phase", "simulation/_loopgen.py",
      "        if k % control_every == 0:\n            measure_k",
      "        if (k + 1) % control_every == 0:\n            measure_k",
      "control instants off by one integration step when control_every > 1",
      ("tests/test_simulation.py",) + HARDWARE),
    M("zoh-torque-drops-fast-part", "simulation/_kernels.py",
      "            tau[i] = tau_s[i] + tau_f[i]\n",
      "            tau[i] = tau_s[i]\n",
      "without actuator limits the held torque is tau_s only (fast torque dropped)",
      ("tests/test_simulation.py", "tests/test_actuation.py", "tests/test_timescale.py")),
    M("delay-off-by-one", "simulation/_kernels.py",
      "src = (k_ctrl - delay) % (delay + 1) if k_ctrl >= delay else 0",
      "src = (k_ctrl - delay + 1) % (delay + 1) if k_ctrl >= delay else 0",
      "measurement delay one control sample short",
      ("tests/test_simulation.py", "tests/test_sensing.py")),
    M("encoder-truncates", "simulation/_kernels.py",
      "th = quantum * np.floor(th / quantum + 0.5)",
      "th = quantum * np.floor(th / quantum)",
      "encoder quantisation truncates instead of rounding to the nearest count",
      ("tests/test_simulation.py", "tests/test_sensing.py")),
    M("rate-limit-wrong-side", "simulation/_kernels.py",
      "        a = prev + step_max\n",
      "        a = prev - step_max\n",
      "torque-rate limiter clamps a rising command to prev - step",
      ("tests/test_simulation.py", "tests/test_actuation.py")),
    M("eso-input-shortfall-sign", "simulation/_kernels.py",
      "dtau[i] += a - cmd",
      "dtau[i] += cmd - a",
      "limit-aware ESO input: the saturation shortfall with the wrong sign",
      ("tests/test_simulation.py", "tests/test_actuation.py")),
    # ------------------------------------------------------------------ metrics
    M("settling-band-edge-one-sided", "simulation/metrics.py",
      "edge = tol[j] if e0 > 0.0 else -tol[j]",
      "edge = tol[j]",
      "settling-time interpolation always to the upper band edge",
      ("tests/test_metrics.py", "tests/test_results.py")),
    M("overshoot-ignores-direction", "simulation/metrics.py",
      "sgn = np.sign(amp)",
      "sgn = np.ones_like(amp)",
      "overshoot measured upwards whatever the direction of the step",
      ("tests/test_metrics.py", "tests/test_results.py")),
    M("rms-without-root", "simulation/metrics.py",
      "val = np.sqrt(np.mean(sq, axis=0))",
      "val = np.mean(sq, axis=0)",
      "Eq. (16) read literally as a mean square error (no square root)",
      ("tests/test_metrics.py", "tests/test_results.py")),
    # ------------------------------------------------------------------ sweep store
    M("compact-keeps-duplicates", "experiments/sweep/store.py",
      "mask.append(i not in seen)",
      "mask.append(True)",
      "compaction keeps duplicate case rows",
      ("tests/test_sweep_store.py", "tests/test_sweep_run.py")),
    M("resume-forgets-finished-cases", "experiments/sweep/store.py",
      "return set(self._done)",
      "return set()",
      "a resumed sweep reruns every finished case",
      ("tests/test_sweep_store.py", "tests/test_sweep_run.py")),
    # ------------------------------------------------------------------ analysis
    M("linearisation-drops-damping", "model/arm.py",
      "A[N:, N:] = -Minv @ self.damping_matrix()",
      "A[N:, N:] = 0.0 * Minv",
      "plant linearisation without the modal damping",
      LINEAR),
)


# ---------------------------------------------------------------------------------------------------- running
def _ignore(directory, names):
    skip = {"__pycache__", ".pytest_cache", "flexarm-report"}
    return [n for n in names if n in skip or n.endswith((".egg-info", ".nbi", ".nbc", ".pyc"))]


def _ignore_keep_cache(directory, names):
    skip = {".pytest_cache", "flexarm-report"}
    return [n for n in names if n in skip or n.endswith((".egg-info", ".pyc"))]


def copy_tree(dest: Path, source: Path = ROOT, keep_cache: bool = False) -> Path:
    """Copy what the tests need into ``dest`` (modification times kept: numba's cache is keyed on them)."""
    ignore = _ignore_keep_cache if keep_cache else _ignore
    dest.mkdir(parents=True, exist_ok=True)
    for d in COPY_DIRS:
        if (source / d).is_dir():
            shutil.copytree(source / d, dest / d, ignore=ignore, copy_function=shutil.copy2, dirs_exist_ok=True)
    for f in COPY_FILES:
        if (source / f).is_file():
            shutil.copy2(source / f, dest / f)
    return dest


def compiled_file(text: str) -> bool:
    """Whether a source file holds numba-compiled functions (``@njit`` / ``@numba.njit`` decorators)."""
    return re.search(r"^\s*@(numba\.)?njit", text, re.M) is not None


def apply(mutation: Mutation, tree: Path) -> Path:
    """Replace the mutation's snippet in ``tree`` (exactly one occurrence, else ``SystemExit``)."""
    path = tree / "src" / "flexarm" / mutation.file
    if not path.is_file():
        raise SystemExit(f"snippet not found: {mutation.name} (no file src/flexarm/{mutation.file})")
    text = path.read_text()
    count = text.count(mutation.old)
    if count == 0:
        raise SystemExit(f"snippet not found: {mutation.name} ({mutation.file}: {mutation.old!r})")
    if count > 1:
        raise SystemExit(f"snippet not unique: {mutation.name} ({count} occurrences in {mutation.file})")
    path.write_text(text.replace(mutation.old, mutation.new))
    return path


def clear_numba_cache(tree: Path, mutation: Mutation) -> bool:
    """Delete the copy's numba cache when the mutated file is compiled code that other files' kernels call.

    numba checks the source stamp of a cached function's own file, not of its callees: a mutated
    ``model/_kernels.py`` (called by the control and simulation kernels) needs every cache cleared; the
    mutated file's own functions and the generated loops (keyed on every kernel file's stamp) are
    recompiled anyway.  Returns whether the cache was cleared.
    """
    text = (tree / "src" / "flexarm" / mutation.file).read_text()
    if not compiled_file(text) or mutation.file != "model/_kernels.py":
        return False
    for p in (tree / "src").rglob("*.nb[ic]"):
        p.unlink()
    return True


def run_pytest(tree: Path, tests, junit: Path, timeout: float, extra=()) -> tuple[int, float, str]:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), MPLBACKEND="Agg", FLEXARM_TEST_PRECOMPILE="0")
    env.pop("NUMBA_CACHE_DIR", None)
    cmd = [sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", "-o", "addopts=", f"--junitxml={junit}",
           *[f"--deselect={d}" for d in DESELECT], *extra, *tests]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
        code, out = proc.returncode, proc.stdout[-3000:] + proc.stderr[-3000:]
    except subprocess.TimeoutExpired as exc:
        # no JUnit XML: the verbose lines printed so far name the tests that failed before the timeout
        text = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        partial = sorted(set(re.findall(r"^(tests/\S+::\S+) (?:FAILED|ERROR)", text, re.M)))
        junit.parent.mkdir(parents=True, exist_ok=True)
        junit.with_suffix(".partial").write_text("\n".join(partial))
        code, out = -1, f"timeout after {timeout:.0f} s ({len(partial)} failures before it)"
    return code, time.perf_counter() - t0, out


def failures(junit: Path) -> list[str]:
    """Node ids (``file::function[param]``) of the failed or erroring test cases of a JUnit XML report."""
    if not junit.is_file():
        partial = junit.with_suffix(".partial")
        return partial.read_text().split() if partial.is_file() else []
    out = []
    for case in ET.parse(junit).getroot().iter("testcase"):
        if case.find("failure") is not None or case.find("error") is not None:
            cls = case.get("classname", "")
            module = cls.replace(".", "/") + ".py" if cls else "?"
            out.append(f"{module}::{case.get('name')}")
    return out


def durations(junit: Path) -> dict:
    """Seconds spent in each test file of a JUnit XML report."""
    out = {}
    if junit.is_file():
        for case in ET.parse(junit).getroot().iter("testcase"):
            key = case.get("classname", "?").replace(".", "/") + ".py"
            out[key] = out.get(key, 0.0) + float(case.get("time") or 0.0)
    return out


def missing_tests(mut: Mutation) -> list[str]:
    """The entries of ``mut.tests`` (a test file, or ``file::function``) that do not exist in today's tree."""
    missing = []
    for t in mut.tests:
        path, _, func = t.partition("::")
        if not (ROOT / path).is_file() or (func and f"def {func}(" not in (ROOT / path).read_text()):
            missing.append(t)
    return missing


def function_of(nodeid: str) -> str:
    """``tests/test_x.py::test_f[param]`` -> ``test_x.py::test_f``."""
    path, _, name = nodeid.partition("::")
    return f"{Path(path).name}::{name.split('[', 1)[0]}"


def run(mutations, args) -> list[dict]:
    rows = []
    # --keep: the directory stays (its template/ is a warm unmutated copy for --template)
    scratch = (contextlib.nullcontext(tempfile.mkdtemp(prefix="flexarm-mutation-")) if args.keep
               else tempfile.TemporaryDirectory(prefix="flexarm-mutation-"))
    with scratch as tmp:
        tmp = Path(tmp)
        if args.keep:
            print(f"copies kept in {tmp}", flush=True)
        if args.template:
            # a copy warmed by an earlier run (--template): its sources must be today's
            template = Path(args.template)
            for f in (ROOT / "src").rglob("*.py"):
                g = template / f.relative_to(ROOT)
                if not g.is_file() or g.read_bytes() != f.read_bytes():
                    raise SystemExit(f"--template {template} is stale: {f.relative_to(ROOT)} differs")
            print(f"unmutated copy with a warm numba cache: {template}", flush=True)
        else:
            template = tmp / "template"
            copy_tree(template)
            print(f"warming numba's cache of the unmutated copy {template} ...", flush=True)
            t0 = time.perf_counter()
            env = dict(os.environ, PYTHONPATH=str(template / "src"), MPLBACKEND="Agg")
            env.pop("NUMBA_CACHE_DIR", None)
            warm = subprocess.run([sys.executable, "-c", "from flexarm.simulation.compilation import "
                                   "compile_simulator; compile_simulator(workers=2, progress=False)"],
                                  cwd=template, env=env, capture_output=True, text=True)
            if warm.returncode:
                raise SystemExit(f"the unmutated copy does not compile:\n{warm.stderr[-3000:]}")
            print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
        baselines = {}
        for i, mut in enumerate(mutations, 1):
            tests = sorted(set(mut.tests))
            if args.baseline and tuple(tests) not in baselines:
                base = tmp / f"base-{len(baselines)}"
                copy_tree(base, template, keep_cache=True)
                code, wall, out = run_pytest(base, tests, base / "junit.xml", args.timeout)
                baselines[tuple(tests)] = set(failures(base / "junit.xml"))
                print(f"baseline {tests}: {len(baselines[tuple(tests)])} failures ({wall:.0f} s)", flush=True)
                shutil.rmtree(base, ignore_errors=True)
            tree = tmp / f"m{i:02d}"
            copy_tree(tree, template, keep_cache=not args.cold)
            # today's tests (a test added since the template was made must count)
            shutil.copytree(ROOT / "tests", tree / "tests", ignore=_ignore, copy_function=shutil.copy2,
                            dirs_exist_ok=True)
            apply(mut, tree)
            cold = args.cold or clear_numba_cache(tree, mut)
            code, wall, out = run_pytest(tree, tests, tree / "junit.xml", args.timeout)
            failed = failures(tree / "junit.xml")
            if args.baseline:
                failed = [f for f in failed if f not in baselines[tuple(tests)]]
            funcs = sorted(set(map(function_of, failed)))
            file_s = durations(tree / "junit.xml")
            row = {"name": mut.name, "file": mut.file, "description": mut.description, "tests": tests,
                   "failed": failed, "functions": funcs, "wall_s": wall, "cold": cold, "exit": code,
                   "file_s": file_s}
            if code not in (0, 1):  # 2: interrupted/collection error, 3+: internal error, -1: timeout
                row["note"] = out.strip().splitlines()[-1] if out.strip() else f"pytest exit {code}"
            rows.append(row)
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
            print(f"[{i}/{len(mutations)}] {mut.name}: caught by {len(funcs)} test functions "
                  f"({len(failed)} test cases), {wall:.0f} s{' (cold numba cache)' if cold else ''}"
                  + (f"  NOTE: {row['note']}" if "note" in row else ""), flush=True)
            if not args.keep:
                shutil.rmtree(tree, ignore_errors=True)
    return rows


def table(rows, limit=4) -> str:
    lines = ["| # | bug | file | caught by (test functions) | count |", "|---|---|---|---|---|"]
    for i, r in enumerate(rows, 1):
        shown = ", ".join(f"`{f}`" for f in r["functions"][:limit])
        if len(r["functions"]) > limit:
            shown += f", ... (+{len(r['functions']) - limit})"
        bug = f"`{r['name']}`: {r['description']}".replace("|", "/")
        lines.append(f"| {i} | {bug} | {r['file']} | {shown or '**none**'} | {len(r['functions'])} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    ap.add_argument("--list", action="store_true", help="list the mutations and their test files")
    ap.add_argument("--check", action="store_true", help="only check that every snippet occurs exactly once")
    ap.add_argument("--only", help="comma-separated mutation names")
    ap.add_argument("--baseline", action="store_true", help="run each test set unmutated first; ignore its failures")
    ap.add_argument("--cold", action="store_true", help="start every mutation from a cold numba cache")
    ap.add_argument("--keep", action="store_true", help="keep the mutated copies (in the temporary directory)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per pytest run (default 3600)")
    ap.add_argument("--min-caught", type=int, default=2, help="test functions that must catch each mutation")
    ap.add_argument("--markdown", help="also write the table to this file")
    ap.add_argument("--template", help="an unmutated copy whose numba cache is warm (e.g. from a run with --keep)")
    ap.add_argument("--jsonl", help="append each mutation's result to this JSON-lines file as it finishes")
    ap.add_argument("--table-from", help="only print the table of a --jsonl file (the last row of each mutation)")
    args = ap.parse_args(argv)
    mutations = list(MUTATIONS)
    names = [m.name for m in mutations]
    if len(set(names)) != len(names):
        raise SystemExit("duplicate mutation names")
    if args.only:
        wanted = [w.strip() for w in args.only.split(",") if w.strip()]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            raise SystemExit(f"unknown mutation(s) {unknown}; --list shows them")
        mutations = [m for m in mutations if m.name in wanted]
    if args.table_from:
        last = {}
        for line in Path(args.table_from).read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                last[row["name"]] = row
        rows = [last[n] for n in names if n in last and (not args.only or n in wanted)]
        print(table(rows))
        if args.markdown:
            Path(args.markdown).write_text(table(rows) + "\n")
        weak = [r["name"] for r in rows if len(r["functions"]) < args.min_caught]
        print(f"\n{len(rows)} mutations; below {args.min_caught}: {weak or 'none'}")
        return 1 if weak else 0
    if args.list:
        for m in mutations:
            print(f"{m.name:36s} {m.file:30s} {m.description}\n{'':36s} tests: {' '.join(sorted(set(m.tests)))}")
        return 0
    # every snippet is checked before anything runs (a moved line stops the run at once)
    with tempfile.TemporaryDirectory(prefix="flexarm-mutation-check-") as tmp:
        for m in mutations:
            src = Path(tmp) / m.name / "src" / "flexarm" / m.file
            src.parent.mkdir(parents=True)
            shutil.copy2(ROOT / "src" / "flexarm" / m.file, src)
            apply(m, Path(tmp) / m.name)
            missing = missing_tests(m)
            if missing:
                raise SystemExit(f"test not found: {', '.join(missing)} (mutation {m.name})")
    print(f"{len(mutations)} mutations, every snippet found exactly once")
    if args.check:
        return 0
    t0 = time.perf_counter()
    rows = run(mutations, args)
    text = table(rows)
    print("\n" + text)
    weak = [r["name"] for r in rows if len(r["functions"]) < args.min_caught]
    print(f"\n{len(rows)} mutations in {time.perf_counter() - t0:.0f} s; caught by >= {args.min_caught} test functions: "
          f"{len(rows) - len(weak)}; below: {weak or 'none'}")
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")
    return 1 if weak else 0


if __name__ == "__main__":
    sys.exit(main())
