"""[simulation] Calls of the plant-side kernels from the generated loops by address, through a process-wide table.

A numba function that calls another one links the callee's LLVM module into its own, and LLVM optimises and
generates machine code for it again: every generated closed loop (:mod:`flexarm.simulation._loopgen`) carried a
copy of the plant step :func:`~flexarm.simulation._kernels.advance_k` and of the design model
:func:`~flexarm.simulation._kernels.design_model_k` (with the mass matrix kernel it calls), about 60 % of the
loop's LLVM module (8-29 % of its compilation time), although each is called once per step and is too large
to be inlined.  :func:`table_call` gives a function that the loop calls in their place: it looks the callee's address
up in a table and calls it with numba's own calling convention (the same arguments and status as the direct
call), so a loop compiles only its own code, and its cached machine code refers to the table (an external
symbol, resolved in every process) rather than to a callee's address or symbol name (which numba's cache does
not keep stable across processes).

Contract: before a loop that calls a kernel this way runs, :func:`register` must have entered the kernel for the
argument types of the call (the loop's Python side does it, :func:`flexarm.simulation._loopgen.register_callees`;
compiling the loop in this process enters them too).  A call that finds no entry raises ``RuntimeError`` naming the
kernel instead of calling it (a loop so stops at its first control step or before its first plant step).  Entries are keyed on the kernel's module, name and argument types, so a loop never calls code
compiled for other types; the address is always that of the kernel as compiled (or loaded from numba's cache) in
this process.
"""

from __future__ import annotations

import hashlib
import inspect
import threading

import llvmlite.binding as ll
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["ROWS", "callee_key", "register", "registered", "table_call"]

#: The table's symbol, resolved by LLVM when a loop is compiled or loaded from numba's cache.
TABLE_SYMBOL = "flexarm_callee_table_v1"
#: Rows of the table: one per (kernel, argument types) in use in the process (a few in practice).
ROWS = 64
# (key, address) per row; key 0: free.  Module-level and never reallocated: its address is the symbol's.
_TABLE = np.zeros((ROWS, 2), dtype=np.int64)
ll.add_symbol(TABLE_SYMBOL, _TABLE.ctypes.data)
_ROWS: dict = {}  # key -> row
_LOCK = threading.Lock()  # entries from several threads (a threaded Dask worker) take distinct rows


def callee_key(dispatcher, argtypes) -> int:
    """The table key of ``dispatcher`` for the numba argument types ``argtypes``: a non-zero 63-bit hash of the
    kernel's module, name and types (the same in every process)."""
    py = dispatcher.py_func
    text = f"{py.__module__}.{py.__qualname__}({', '.join(str(t) for t in argtypes)})"
    return int.from_bytes(hashlib.sha1(text.encode()).digest()[:8], "little") >> 1 | 1


def register(dispatcher, argtypes) -> int:
    """Compile ``dispatcher`` for ``argtypes`` (or load it from numba's cache), enter its address in the table, and
    return its key.  Registering an entry again does nothing."""
    argtypes = tuple(argtypes)
    key = callee_key(dispatcher, argtypes)
    if key in _ROWS:
        return key
    cres = dispatcher.overloads.get(argtypes)
    if cres is None:
        dispatcher.compile(argtypes)
        cres = dispatcher.overloads[argtypes]
    address = cres.library.get_pointer_to_function(cres.fndesc.mangled_name)
    with _LOCK:
        if key not in _ROWS:
            if len(_ROWS) >= ROWS:
                raise RuntimeError(f"flexarm's table of compiled callees is full ({ROWS} kernels and argument types)")
            row = len(_ROWS)
            _TABLE[row, 1] = address
            _TABLE[row, 0] = key  # the key last: a row with a key always has its address
            _ROWS[key] = row
    return key


def registered(dispatcher, argtypes) -> bool:
    """Whether :func:`register` has entered ``dispatcher`` for ``argtypes`` in this process."""
    return callee_key(dispatcher, tuple(argtypes)) in _ROWS


def _table(module):
    gv = module.globals.get(TABLE_SYMBOL)
    if gv is None:
        gv = ir.GlobalVariable(module, ir.ArrayType(ir.IntType(64), 2 * ROWS), TABLE_SYMBOL)
        gv.linkage = "external"
    return gv


def _caller_intrinsic(dispatcher):
    name = dispatcher.py_func.__qualname__

    @intrinsic
    def call_by_address(typingctx, args):
        if not isinstance(args, types.BaseTuple):
            return None
        argtypes = tuple(args)
        # compiled (or loaded) here for the loop's types, and entered: a loop compiled in this process runs at once
        key = register(dispatcher, argtypes)
        restype = dispatcher.overloads[argtypes].signature.return_type
        message = (f"flexarm: the compiled {name} for this loop's argument types is not registered "
                   "(flexarm.simulation._callee_table.register)")

        def codegen(context, builder, sig, llargs):
            i64 = ir.IntType(64)
            zero32 = ir.Constant(ir.IntType(32), 0)
            table = _table(builder.module)
            cc = context.call_conv
            fnty = cc.get_function_type(restype, argtypes)
            # the address, looked up at the first call of this call site in each run of the calling function and
            # kept in a slot of its own (zero at the function's entry: numba's alloca_once), so that a call in a
            # loop costs a compare of a register, not a scan of the table
            slot = cgutils.alloca_once(builder, i64, name="callee_address")
            with builder.if_then(builder.icmp_unsigned("==", builder.load(slot), ir.Constant(i64, 0)), likely=False):
                # the row of ``key``: rows are filled from the first, so the scan stops at the first free one
                with cgutils.for_range(builder, ir.Constant(i64, ROWS)) as loop:
                    at = builder.mul(loop.index, ir.Constant(i64, 2))
                    k = builder.load(builder.gep(table, [zero32, at]))
                    with builder.if_then(builder.icmp_unsigned("==", k, ir.Constant(i64, key))):
                        builder.store(builder.load(builder.gep(table, [zero32, builder.add(at, ir.Constant(i64, 1))])),
                                      slot)
                        loop.do_break()
                    with builder.if_then(builder.icmp_unsigned("==", k, ir.Constant(i64, 0))):
                        loop.do_break()
                with builder.if_then(builder.icmp_unsigned("==", builder.load(slot), ir.Constant(i64, 0)),
                                     likely=False):
                    cc.return_user_exc(builder, RuntimeError, (message,))
            address = builder.load(slot)
            fn = builder.inttoptr(address, fnty.as_pointer())
            values = [builder.extract_value(llargs[0], i) for i in range(len(argtypes))]
            status, result = _call(cc, context, builder, fn, fnty, restype, argtypes, values)
            with cgutils.if_unlikely(builder, status.is_error):
                cc.return_status_propagate(builder, status)
            return result

        return restype(args), codegen

    return call_by_address


def _call(cc, context, builder, fn, fnty, restype, argtypes, values):
    """numba's ``CPUCallConv.call_function`` for a function pointer (that one wants an ``ir.Function``)."""
    from numba.core.callconv import excinfo_t

    retty = cc.get_return_type(restype).pointee
    retvaltmp = cgutils.alloca_once(builder, retty)
    builder.store(cgutils.get_null_value(retty), retvaltmp)
    excinfoptr = cgutils.alloca_once(builder, ir.PointerType(excinfo_t), name="excinfo")
    realargs = [retvaltmp, excinfoptr] + list(cc._get_arg_packer(argtypes).as_arguments(builder, values))
    code = builder.call(fn, realargs)
    status = cc._get_return_status(builder, code, builder.load(excinfoptr))
    return status, context.get_returned_value(builder, restype, builder.load(retvaltmp))


def table_call(dispatcher):
    """A function with ``dispatcher``'s parameters, to be inlined into a numba function (numba IR,
    ``inline="always"``), that calls the compiled ``dispatcher`` by its address in the table (see the module's
    docstring) and returns what it returns."""
    params = list(inspect.signature(dispatcher.py_func).parameters)
    call = _caller_intrinsic(dispatcher)
    src = f"def call_{dispatcher.py_func.__name__}({', '.join(params)}):\n    return _call(({', '.join(params)},))\n"
    ns = {"_call": call}
    exec(compile(src, f"<flexarm table call of {dispatcher.py_func.__qualname__}>", "exec"), ns)
    return numba.njit(inline="always")(ns[f"call_{dispatcher.py_func.__name__}"])
