"""[simulation] The compiled closed loop of a controller composition, generated and cached on disk.

For a :class:`flexarm.controllers.Controller` the loop is generated as Python
source in which every part's compiled step is called directly (numba then
compiles the whole loop as one function: the parts' code is inlined; no
indirection at run time), the loop's own bookkeeping kernels (sensors, actuators,
saving) are pasted in as statements (:func:`_paste_calls`), and the plant step and
the design model, each called once per step and too large to inline, are called by address
(:mod:`flexarm.simulation._callee_table`: linked in, LLVM optimised and
generated their machine code again in every loop: 8-29 % of a loop's
compilation), ``exec``-ed with this file as its
source file (past its last line) and compiled with ``numba.njit(cache=True)``:
numba's on-disk cache then holds it across processes (sweep and reproduction
workers load it instead of compiling).  The function's name carries a hash of
the composition -- each step function's module, name and source-file stamp
(modification time and size), the parts' array and signal layout -- and of
flexarm's own kernel files, so an edited part (or flexarm) gets a new loop,
never a stale cached one.  Parts whose source file cannot be found (defined in
an interactive session) give a loop compiled in this process only.

Measured alternatives (``docs/controllers.md``): passing the parts' dispatchers
as arguments makes numba specialise per function but never hit its disk cache
(the dispatcher's type is keyed on the object); first-class function types
cache and cost nothing per call, but fix the argument types of every step, so
a part could not bring its own arrays.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import os
import re
import textwrap
from dataclasses import dataclass

import numba
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from ..control.contract import BUS_FIELDS, Bus
from ._callee_table import register, table_call

__all__ = ["LoopPlan", "loop_plan", "compiled_loop", "loop_source", "compile_callees", "register_callees"]

# generated code is attributed to this file from this line on (numba's cache keys on file and line)
_LINE_OFFSET = 100_000
_LOOPS: dict = {}


@dataclass(frozen=True)
class LoopPlan:
    """Static layout of a composition: what the generated loop depends on.

    ``slots``: per part in execution order ``(role, step, n_arrays)``; ``inverse`` the
    decoupling's inverse and the index of the decoupling slot; ``signals``: per
    recorded signal ``(slot, array index)``; ``key``: the hash naming the loop;
    ``cacheable``: whether every step has a source file (numba's disk cache).
    """

    slots: tuple
    inverse: tuple
    signals: tuple
    needs_design: bool
    key: str
    cacheable: bool


def _stamp(path):
    try:
        st = os.stat(path)
    except (OSError, TypeError):
        return None
    return (st.st_mtime_ns, st.st_size)


def _identity(fn, what):
    """``(module, qualname, file, stamp)`` of a compiled step; TypeError if it is not a numba dispatcher."""
    if not isinstance(fn, numba.core.registry.CPUDispatcher):
        raise TypeError(f"{what} must be a numba.njit function (a CPUDispatcher), got {type(fn).__name__}: "
                        "decorate it with @numba.njit, or leave compiled_step = None and give only a "
                        "python_step (the slow path)")
    py = fn.py_func
    try:
        path = inspect.getfile(py)
    except TypeError:
        path = None
    return (py.__module__, py.__qualname__, path, _stamp(path))


_OWN_FILES = None


def _own_stamps():
    global _OWN_FILES
    if _OWN_FILES is None:
        from ..control import _kernels as ck
        from ..model import _kernels as dk
        from . import _callee_table as ct
        from . import _kernels as sk

        _OWN_FILES = (__file__, sk.__file__, ck.__file__, dk.__file__, ct.__file__)
    return tuple(_stamp(p) for p in _OWN_FILES)


#: Plans by the identity of the compositions' compiled steps and layout (bounded): the per-call set-up of
#: ``flexarm.simulate`` then skips the hashing and the file stamps (``os.stat``) of every step.  Keyed on the
#: dispatcher objects themselves: an edited and re-imported part is a new dispatcher, hence a new plan.
_PLANS: dict = {}
_PLANS_SIZE = 256


def loop_plan(controller, array_names) -> LoopPlan:
    """The :class:`LoopPlan` of ``controller`` given each part's array names (execution order)."""
    try:
        ident = (tuple((role, part.compiled_step, tuple(names), tuple(part.signals.items()),
                        part.compiled_inverse if role == "decoupling" else None)
                       for (role, part), names in zip(controller.parts, array_names)),
                 controller.needs_design_model)
        hash(ident)
    except TypeError:  # an unhashable step or signal map: no memo
        return _loop_plan(controller, array_names)
    plan = _PLANS.get(ident)
    if plan is None:
        plan = _loop_plan(controller, array_names)
        if plan.cacheable:  # a process-only loop is keyed on the controller object: not memoised
            if len(_PLANS) >= _PLANS_SIZE:
                _PLANS.pop(next(iter(_PLANS)))
            _PLANS[ident] = plan
    return plan


def _loop_plan(controller, array_names) -> LoopPlan:
    """:func:`loop_plan`, computed."""
    slots, ids, signals = [], [], []
    cacheable = True
    inverse = None
    for j, ((role, part), names) in enumerate(zip(controller.parts, array_names)):
        ident = _identity(part.compiled_step, f"{role} part {part.label}: compiled_step")
        cacheable &= ident[3] is not None
        slots.append((role, part.compiled_step, len(names)))
        ids.append((role, ident, tuple(names)))
        for sig_name, arr_name in part.signals.items():
            signals.append((j, list(names).index(arr_name), sig_name))
        if role == "decoupling":
            inv = _identity(part.compiled_inverse, f"decoupling part {part.label}: compiled_inverse")
            cacheable &= inv[3] is not None
            inverse = (part.compiled_inverse, j)
            ids.append(("inverse", inv))
    needs = controller.needs_design_model
    text = repr((tuple(ids), tuple((j, a) for j, a, _ in signals), needs, _own_stamps(), numba.__version__))
    key = hashlib.sha1(text.encode()).hexdigest()[:16]
    if not cacheable:
        key += f"_p{os.getpid()}_{id(controller):x}"
    return LoopPlan(slots=tuple(slots), inverse=inverse, signals=tuple(signals), needs_design=needs, key=key,
                    cacheable=cacheable)


@intrinsic
def keep_alive(typingctx, arr):
    """A use of the array ``arr`` that does nothing.

    numba releases an array after its last use.  An array that a function allocates and only reads and writes
    through borrowed views (:func:`flexarm.model._kernels._borrow`, :func:`scratch_view`: they hold no reference)
    would so be freed before those views are used, and a later allocation (a part's temporary, another thread)
    could reuse its memory.  A call of ``keep_alive`` after the last use of the views keeps the array until then.
    """
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        return context.get_dummy_value()

    return types.none(arr), codegen


_HEADER = '''def {name}(plant, p_stiff, design, Cq, ipar, fpar, ref, x, xd, limits, noise_theta, noise_q, tau_max, tau_rate,
        outs, parts, sig_src, sig_out):
    """Closed loop of one controller composition (generated by flexarm.simulation._loopgen)."""
    n = tau_max.shape[0]
    Np = x.shape[0]
    nqd = Cq.shape[0]
    Nd = n + nqd
    n_steps = ipar[0]
    control_every = ipar[1]
    save_every = ipar[2]
    act_on = ipar[3] == 1
    aware = ipar[4] == 1
    delay = ipar[5]
    needs_design = ipar[6] == 1
    dt = fpar[0]
    Tc = fpar[1]
    quantum = fpar[2]
    rate_limit = fpar[3]
    # every scratch and bus array sized exactly (plant: Np; design model: Nd; joints: n; modes: nqd), a borrowed
    # view of one zeroed block (_scratch_source: no reference of their own, so no _borrow); keep_alive, after the
    # loop, keeps the block allocated until the loop returns (numba frees an array after its last use)
{scratch}
    pb_b = (pb_0, pb_1, pb_2, pb_3, pb_4)
    bus = Bus({bus_args})
    plant_b, design_b = borrow_all(plant), borrow_all(design)
    p_stiff_b, Cq_b, ref_b, x_b, xd_b = _borrow(p_stiff), _borrow(Cq), _borrow(ref), _borrow(x), _borrow(xd)
    limits_b, noise_theta_b, noise_q_b = _borrow(limits), _borrow(noise_theta), _borrow(noise_q)
    tau_max_b, tau_rate_b = _borrow(tau_max), _borrow(tau_rate)
    outs_b = borrow_all(outs)
{part_borrow}
    b_ref, b_r, b_v, b_u = bus.ref, bus.r, bus.v, bus.u_prev
    k_ctrl = 0
    row = 0
    for k in range(n_steps + 1):
        if k % control_every == 0:
            measure_k(k_ctrl, x_b, xd_b, Cq_b, quantum, noise_theta_b, noise_q_b, delay, ring_b, bus.theta_m,
                      bus.dtheta_m, bus.q_m, bus.dq_m)
            for i in range(n):
                b_ref[i, 0] = ref_b[k_ctrl, i, 0]
                b_ref[i, 1] = ref_b[k_ctrl, i, 1]
                b_ref[i, 2] = ref_b[k_ctrl, i, 2]
            t = k * dt
{control}
            k_ctrl += 1
        if k % save_every == 0:
            save_k(row, k * dt, x_b, xd_b, bus, outs_b)
{record}
            row += 1
        if k == n_steps:
            break
        st = advance_k(x_b, xd_b, bus.tau, dt, plant_b, p_stiff_b, pb_b, stage_b, limits_b, rate_limit)
        if st != 0:
            return st, k + 1
    keep_alive(scratch)
    return 0, n_steps
'''


#: The loop's own scratch arrays after the bus fields, ``(name, shape)`` in the block's order: the plant step's
#: M, H, rhs, L and work rows, the RK4 stages, the design model's state, rates and work rows, the slow torque
#: limit's increment, the sensor delay ring (last: its length is the delay's).
_SCRATCH = (("pb_0", "(Np, Np)"), ("pb_1", "(Np,)"), ("pb_2", "(Np,)"), ("pb_3", "(Np, Np)"),
            ("pb_4", "(WORK_ROWS, Np)"), ("stage_b", "(6, Np)"), ("xs_b", "(Nd,)"), ("vs_b", "(Nd,)"),
            ("dwork_b", "(WORK_ROWS, Nd)"), ("dtau_b", "(n,)"), ("ring_b", "(delay + 1, 2 * Nd)"))


def _scratch_source() -> str:
    """The template's scratch and bus arrays as borrowed views of one zeroed block ``scratch`` (see :data:`_HEADER`).

    One allocation, so that numba releases one array, not 26, at every return of the loop. Each view starts on a
    64-byte line, the bus fields first, then :data:`_SCRATCH`. Allocated one by one and used only through borrowed
    views, the arrays were freed by numba after their last use, the borrow before the loop: a later allocation
    (a part's temporary) could land on them (tests/test_contract.py). Measured against that form with
    ``keep_alive`` on the 26 arrays (docs/performance.md, section 1): PD and CT-LQR 10-25 % faster per step, the
    rest within the noise.
    """
    arrays = [(f"bus_{f}", s) for f, s, _ in BUS_FIELDS] + list(_SCRATCH)
    # the bus fields' shapes name the design model's mode count nq; the loop calls it nqd
    dims = [[{"nq": "nqd"}.get(d, d) for d in shape.strip("()").rstrip(",").split(", ")] for _, shape in arrays]
    sizes = [" * ".join(f"({d})" if " " in d else d for d in ds) for ds in dims]
    lines = ["    o_" + arrays[0][0] + " = 0"]
    lines += [f"    o_{name} = o_{prev} + ({size} + 7) // 8 * 8"
              for (name, _), (prev, _), size in zip(arrays[1:], arrays, sizes)]
    lines.append(f"    scratch = np.zeros(o_{arrays[-1][0]} + {sizes[-1]})")
    lines += [f"    {name} = scratch_view(scratch, o_{name}, {ds[0] if len(ds) == 1 else '(' + ', '.join(ds) + ')'})"
              for (name, _), ds in zip(arrays, dims)]
    return "\n".join(lines)


@intrinsic
def scratch_view(typingctx, block, offset, shape):
    """The C-contiguous float64 array of ``shape`` (an integer or a tuple of them) that starts ``offset`` elements into
    the 1-D float64 array ``block``, as a borrowed view (no reference: valid while ``block`` lives, see
    :func:`keep_alive`).  Unchecked: the caller sizes ``block``.  A few instructions, where a slice and a reshape
    would compile numba's general checks (~2.7 s more compile time per loop for the template's 26 views)."""
    if not (isinstance(block, types.Array) and block.ndim == 1 and block.dtype == types.float64
            and block.layout == "C" and isinstance(offset, types.Integer)):
        return None
    if isinstance(shape, types.Integer):
        ndim = 1
    elif isinstance(shape, types.UniTuple) and isinstance(shape.dtype, types.Integer):
        ndim = shape.count
    else:
        return None
    out = types.Array(types.float64, ndim, "C")

    def codegen(context, builder, sig, args):
        base = make_array(sig.args[0])(context, builder, args[0])
        intp = context.get_value_type(types.intp)
        off = context.cast(builder, args[1], sig.args[1], types.intp)
        if ndim == 1:
            dims = [context.cast(builder, args[2], sig.args[2], types.intp)]
        else:
            dims = [context.cast(builder, v, sig.args[2].dtype, types.intp)
                    for v in cgutils.unpack_tuple(builder, args[2], ndim)]
        itemsize = context.get_constant(types.intp, 8)
        strides, acc = [], itemsize
        for d in reversed(dims):
            strides.insert(0, acc)
            acc = builder.mul(acc, d)
        view = make_array(out)(context, builder)
        populate_array(view, data=builder.gep(base.data, [off]), shape=cgutils.pack_array(builder, dims, intp),
                       strides=cgutils.pack_array(builder, strides, intp), itemsize=itemsize, meminfo=None)
        return view._getvalue()

    return out(block, offset, shape), codegen


def loop_source(plan: LoopPlan, name: str) -> str:
    """Python source of the generated loop ``name`` for ``plan`` (readable; see :func:`compiled_loop`)."""
    bus_args = ", ".join(f"bus_{f}" for f, _, _ in BUS_FIELDS)
    part_borrow = "\n".join(f"    p{j} = borrow_all(parts[{j}])" + "".join(f"\n    p{j}_{a} = p{j}[{a}]" for a in range(m))
                            for j, (_, _, m) in enumerate(plan.slots))
    ctl = []
    ind = " " * 12

    def arrays(j):
        return "".join(f", p{j}_{a}" for a in range(plan.slots[j][2]))

    def call(j):
        return f"{ind}if not _step{j}(k_ctrl, t, bus{arrays(j)}):\n{ind}    return {10 + j}, k"

    roles = [r for r, _, _ in plan.slots]
    j = 0
    while roles[j] == "prefilter":  # prefilter(s): each one shapes the previous one's output
        if j:
            ctl.append(f"{ind}for i in range(n):\n{ind}    b_ref[i, 0] = b_r[i, 0]\n{ind}    b_ref[i, 1] = b_r[i, 1]\n"
                       f"{ind}    b_ref[i, 2] = b_r[i, 2]")
        ctl.append(call(j))
        j += 1
    ctl.append(f"{ind}estimator_defaults_k(bus.theta_m, bus.dtheta_m, bus.dq_m, bus.xhat, bus.dq_hat)")
    while roles[j] == "estimator":
        ctl.append(call(j))
        j += 1
    if plan.needs_design:
        ctl.append(f"{ind}if needs_design:\n{ind}    design_model_k(bus.theta_m, bus.xhat, design_b, bus.M, bus.H, "
                   f"xs_b, vs_b, dwork_b)")
    ctl.append(call(j))  # slow law
    j += 1
    dec = j
    ctl.append(call(j))  # decoupling
    j += 1
    ctl.append(f"{ind}if aware:\n{ind}    limit_slow_k(bus.tau_s, bus.tau, tau_max_b, tau_rate_b, Tc, dtau_b)")
    ctl.append(call(j))  # fast law
    ctl.append(f"{ind}actuate_k(act_on, aware, bus.tau_s, bus.tau_f, bus.tau, tau_max_b, tau_rate_b, Tc, dtau_b)")
    ctl.append(f"{ind}for i in range(n):\n{ind}    b_u[i] = b_v[i]")
    ctl.append(f"{ind}if aware:\n{ind}    if not _inverse(k_ctrl, t, bus, dtau_b{arrays(dec)}):\n{ind}        return 30, k\n"
               f"{ind}    for i in range(n):\n{ind}        b_u[i] += dtau_b[i]")
    rec = "\n".join(f"            record_k(sig_src[{s}], sig_out[{s}], row)" for s in range(len(plan.signals)))
    src = _HEADER.format(name=name, scratch=_scratch_source(), bus_args=bus_args,
                         part_borrow=part_borrow, control="\n".join(ctl), record=rec or "            pass")
    return _paste_calls(src)


#: The loop's own bookkeeping kernels of :mod:`flexarm.simulation._kernels` whose statements :func:`loop_source`
#: pastes in place of their calls (:func:`_paste_calls`).
_PASTED_KERNELS = ("measure_k", "estimator_defaults_k", "limit_slow_k", "actuate_k", "save_k", "record_k")


def _kernel_statements(kernel, arguments, indent: int, prefix: str) -> str:
    """The statements of the compiled ``kernel``'s Python function with its parameters bound to the expressions
    ``arguments``, at ``indent`` spaces: what a call of it does, as text.

    Its locals are renamed with ``prefix``; a parameter bound to a plain name that the body does not assign is that
    name, any other parameter a local assigned from its expression first; the docstring and the rebinding of a
    parameter to its borrowed view (``a = _borrow(a)``: the loop's arrays are borrowed views already) are left out.
    A kernel with a ``return`` statement is refused (``ValueError``): a pasted return would leave the loop.
    """
    fn = kernel.py_func
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    func = tree.body[0]
    params = [a.arg for a in func.args.args]
    if len(params) != len(arguments):
        raise ValueError(f"{fn.__name__}: {len(arguments)} arguments for {len(params)} parameters")
    body = func.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    if any(isinstance(node, ast.Return) for st in body for node in ast.walk(st)):
        raise ValueError(f"{fn.__name__} has a return statement: it cannot be pasted into the loop")

    def self_borrow(target, value):
        return (isinstance(target, ast.Name) and target.id in params and isinstance(value, ast.Call)
                and getattr(value.func, "id", None) == "_borrow" and len(value.args) == 1
                and isinstance(value.args[0], ast.Name) and value.args[0].id == target.id)

    kept = []
    for st in body:
        if isinstance(st, ast.Assign) and len(st.targets) == 1:
            targets = st.targets[0].elts if isinstance(st.targets[0], ast.Tuple) else [st.targets[0]]
            values = st.value.elts if isinstance(st.value, ast.Tuple) else [st.value]
            if len(targets) == len(values):
                pairs = [(t, v) for t, v in zip(targets, values) if not self_borrow(t, v)]
                if not pairs:
                    continue
                if len(pairs) < len(targets):
                    st = ast.Assign(targets=[ast.Tuple(elts=[t for t, _ in pairs], ctx=ast.Store())],
                                    value=ast.Tuple(elts=[v for _, v in pairs], ctx=ast.Load()), lineno=st.lineno)
        kept.append(st)
    stored = {node.id for st in kept for node in ast.walk(st) if isinstance(node, ast.Name)
              and isinstance(node.ctx, ast.Store)}
    names, first = {}, []
    for par, arg in zip(params, arguments):
        if arg.isidentifier() and par not in stored:
            names[par] = arg
        else:
            names[par] = prefix + par
            first.append(f"{prefix}{par} = {arg}")
    for name in stored:
        names.setdefault(name, prefix + name)

    class _Rename(ast.NodeTransformer):
        def visit_Name(self, node):
            return ast.copy_location(ast.Name(id=names.get(node.id, node.id), ctx=node.ctx), node)

    lines = first + [ast.unparse(_Rename().visit(st)) for st in kept]
    return textwrap.indent("\n".join(lines), " " * indent)


def _paste_calls(src: str) -> str:
    """``src`` with every call statement of a kernel of :data:`_PASTED_KERNELS` replaced by its statements
    (:func:`_kernel_statements`).

    numba's own inlining (``inline="always"``) of the six kernels cost 0.4-0.8 s (6-15 %) of a loop's compilation
    measured alone (the paper's compositions and a minimal one), 1.3-2.3 s per loop in a cold test session (two
    loops compiling beside each other; docs/testing.md): it builds and copies the callee's IR at each call and
    then re-analyses the grown function, where the text is compiled once with the loop.  The same statements, so
    the same machine arithmetic (the loops' results are unchanged bit for bit).
    """
    from . import _kernels as sk

    count = 0
    for kname in _PASTED_KERNELS:
        pattern = re.compile(r"^( *)" + kname + r"\(.*?\)\n", flags=re.S | re.M)
        while True:
            m = pattern.search(src)
            if m is None:
                break
            args = [ast.unparse(a) for a in ast.parse(m.group(0).strip()).body[0].value.args]
            text = _kernel_statements(getattr(sk, kname), args, len(m.group(1)), f"_{kname[:-2]}{count}_")
            src = src[:m.start()] + f"{m.group(1)}# {kname}({', '.join(args)}), its statements\n" + text + "\n" \
                + src[m.end():]
            count += 1
    return src


def _inlined(step):
    """The step re-jitted with ``inline="always"``: numba inlines it into the loop (its own options kept)."""
    opts = dict(step.targetoptions)
    opts.pop("cache", None)
    opts.pop("nopython", None)
    opts["inline"] = "always"
    return numba.njit(**opts)(step.py_func)


def compiled_loop(plan: LoopPlan):
    """The numba dispatcher of the generated loop of ``plan`` (one per composition and process)."""
    loop = _LOOPS.get(plan.key)
    if loop is not None:
        return loop
    from ..model._kernels import WORK_ROWS, _borrow
    from . import _kernels as sk

    name = "closed_loop_" + plan.key
    ns = {"__name__": __name__, "np": __import__("numpy"), "Bus": Bus, "WORK_ROWS": WORK_ROWS, "_borrow": _borrow,
          "borrow_all": sk.borrow_all, "design_model_k": table_call(sk.design_model_k),
          "advance_k": table_call(sk.advance_k), "keep_alive": keep_alive, "scratch_view": scratch_view}
    for nm in _PASTED_KERNELS:  # the globals their pasted statements read (sk._limit_torque, ...)
        fn = getattr(sk, nm).py_func
        for g in fn.__code__.co_names:
            if g in fn.__globals__:
                ns.setdefault(g, fn.__globals__[g])
    # the loop's own bookkeeping kernels are pasted in as statements (_paste_calls): as calls each passed the bus or
    # the outputs, tens of arrays, by value; inlined, the eight built-in compositions ran 7-39 % faster per step
    # (the paper's three 19-39 %; docs/performance.md, section 1), and pasted they compile ~0.5 s faster than
    # inlined by numba.  The plant step (advance_k) and the design model stay calls, by address
    # (flexarm.simulation._callee_table; register_callees enters them before a loop from the cache runs).
    for j, (_, step, _) in enumerate(plan.slots):
        ns[f"_step{j}"] = _inlined(step)
    ns["_inverse"] = _inlined(plan.inverse[0])
    src = loop_source(plan, name)
    exec(compile("\n" * _LINE_OFFSET + src, __file__, "exec"), ns)
    # no C-callable wrapper (numba's first-class function values; unused): ~0.5 s less compile time per loop
    loop = numba.njit(cache=plan.cacheable, nogil=True, no_cfunc_wrapper=True)(ns[name])
    _LOOPS[plan.key] = loop
    return loop


def compile_callees(setup, which: str) -> None:
    """Compile (or load from numba's cache) one of the loop's plant-side callees alone, and enter it in the table
    the loop calls it through (:mod:`flexarm.simulation._callee_table`).

    ``which``: ``"plant"`` -- the plant step :func:`flexarm.simulation._kernels.advance_k` (RK4 on Eq. 1; most of
    the first compilation: it holds the dynamics); ``"design"`` -- the design-model evaluation
    :func:`~flexarm.simulation._kernels.design_model_k` (only if the composition calls it).  The argument types
    are those that the template :data:`_HEADER` passes (borrowed views have their array's type), the types the
    loop's calls look up; :func:`flexarm.simulation.compilation.compile_simulator` compiles the two in two
    processes at once, before the loops.  Nothing of ``setup`` is run or changed.  A type that no longer matched
    the template would cost a second compilation, in the loop's own (tests/test_boundscheck.py checks that no loop
    of its grid compiles them again).
    """
    args = _callee_args(setup, which)
    if args is not None:
        register(args[0], tuple(numba.typeof(a) for a in args[1]))


#: The loop arguments that the callees' argument types depend on (the rest are the loop's own scratch views).
_CALLEE_INPUTS = ("x", "xd", "fpar", "plant", "p_stiff", "limits", "tau_max", "design", "Cq")
#: numba's fingerprints of those arguments' types whose callees this process has entered (bounded).
_REGISTERED: set = set()
_REGISTERED_SIZE = 256


def register_callees(setup) -> None:
    """Enter the plant step and, if the composition calls it, the design model in the table the loop of ``setup``
    calls them through (:mod:`flexarm.simulation._callee_table`), for the argument types the loop passes them;
    compiles them or loads them from numba's cache if this process has not.  Needed before a loop loaded from
    numba's cache runs (:func:`flexarm.simulation.loop.compiled_loop_for` calls it).  A second call for arguments
    of the same types costs one fingerprint of them (~1 us), not the ~0.7 ms of typing them."""
    try:
        from numba._dispatcher import compute_fingerprint

        token = (setup.controller.needs_design_model, compute_fingerprint(tuple(setup.arg(a) for a in _CALLEE_INPUTS)))
    except (ImportError, NotImplementedError, TypeError, ValueError):  # no such numba API, or a value it cannot type
        token = None
    if token is not None and token in _REGISTERED:
        return
    for which in ("plant", "design"):
        compile_callees(setup, which)
    if token is not None:
        if len(_REGISTERED) >= _REGISTERED_SIZE:
            _REGISTERED.clear()
        _REGISTERED.add(token)


def _callee_args(setup, which):
    """``(kernel, arguments)``: the callee ``which`` and arguments of the numba types the template passes it."""
    import numpy as np

    from ..model._kernels import WORK_ROWS
    from . import _kernels as sk

    n = setup.arg("tau_max").shape[0]
    fpar = setup.arg("fpar")
    if which == "plant":
        x, xd = setup.arg("x"), setup.arg("xd")
        Np = x.shape[0]
        pb = (np.empty((Np, Np)), np.empty(Np), np.empty(Np), np.empty((Np, Np)), np.empty((WORK_ROWS, Np)))
        return sk.advance_k, (x, xd, np.zeros(n), fpar[0], setup.arg("plant"), setup.arg("p_stiff"), pb,
                              np.empty((6, Np)), setup.arg("limits"), fpar[3])
    if which == "design":
        if not setup.controller.needs_design_model:
            return None
        Nd = n + setup.arg("Cq").shape[0]
        return sk.design_model_k, (np.zeros(n), np.zeros((n, 3)), setup.arg("design"), np.zeros((Nd, Nd)),
                                   np.zeros(Nd), np.zeros(Nd), np.zeros(Nd), np.zeros((WORK_ROWS, Nd)))
    raise ValueError(f"which = {which!r} is not allowed: must be 'plant' or 'design'")
