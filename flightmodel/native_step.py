"""JSBSim's step and property reads called from compiled code, where this jsbsim allows it.

A headless flight's hot loop is ``fdm.run()`` and the 15 property reads of the raw sample row
(:data:`flightmodel.aircraft.SAMPLE_PROPERTIES`), 200 times a second of flight. Through the
Python binding, each of those 16 calls costs tens of nanoseconds of Python call overhead over
its C++ work: about 0.6 µs a step, a tenth of JSBSim's own time (``bench/run_paper.py``).
The jsbsim wheel exports the C++ functions themselves (``JSBSim::FGFDMExec::Run()`` and
``SGPropertyNode::getDoubleValue() const``), and the binding's objects hold the C++ pointers
they wrap. :func:`native_stepper` finds both, for the jsbsim builds whose object layout is
known (:data:`KNOWN_LAYOUTS`), checks them, and returns a :class:`NativeStepper` whose
compiled loop makes the same calls with no Python in between: the same rows, bit for bit
(``tests/test_native_step.py`` flies both paths). Anything else (another jsbsim version,
another platform, a missing symbol, a pointer that does not check out, or
``FLIGHTNAV_NATIVE_STEP=0`` in the environment) gives None, and
:meth:`flightmodel.aircraft.Aircraft.run_steps` (the Python path) flies instead.

What the compiled path cannot do: turn a C++ exception thrown inside ``Run()`` into a Python
exception, as the binding does. jsbsim throws while loading and trimming, not while stepping
a loaded model; if it ever did, the process would end, and the flight file's journal would
still hold every row written (``flightnav recover``).
"""

from __future__ import annotations

import ctypes
import os
import sys
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

#: Environment variable that turns the compiled path off (``0``).
ENV = "FLIGHTNAV_NATIVE_STEP"


@dataclass(frozen=True)
class Layout:
    """Where one jsbsim build keeps its C++ pointers, and the symbols it exports."""

    exec_size: int  # the FGFDMExec wrapper's tp_basicsize
    exec_ptrs: tuple[int, ...]  # offsets that all hold the FGFDMExec* (base and derived pointer)
    node_size: int  # the FGPropertyNode wrapper's tp_basicsize
    node_ptr: int  # offset of its SGSharedPtr's raw pointer
    run_symbol: str
    get_symbol: str
    set_symbol: str


#: Layouts read off the jsbsim wheels named (Cython's object layout: PyObject_HEAD, the vtable
#: pointer, then the ``cdef`` fields in order), for 64-bit Linux.
KNOWN_LAYOUTS = {
    "1.3.3": Layout(exec_size=40, exec_ptrs=(16, 24), node_size=32, node_ptr=24,
                    run_symbol="_ZN6JSBSim9FGFDMExec3RunEv",
                    get_symbol="_ZNK14SGPropertyNode14getDoubleValueEv",
                    set_symbol="_ZN14SGPropertyNode14setDoubleValueEd"),
}


@intrinsic
def _call_run(typingctx, fn, obj):
    """``bool fn(void* obj)`` through the address ``fn`` (``FGFDMExec::Run``)."""
    sig = types.boolean(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        f = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(8), [ptr]).as_pointer())
        r = builder.call(f, [builder.inttoptr(args[1], ptr)])
        return builder.icmp_unsigned("!=", r, ir.Constant(ir.IntType(8), 0))

    return sig, codegen


@intrinsic
def _call_get(typingctx, fn, obj):
    """``double fn(const void* obj)`` through the address ``fn`` (``getDoubleValue``)."""
    sig = types.float64(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        f = builder.inttoptr(args[0], ir.FunctionType(ir.DoubleType(), [ptr]).as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], ptr)])

    return sig, codegen


@intrinsic
def _call_set(typingctx, fn, obj, value):
    """``bool fn(void* obj, double value)`` through the address ``fn`` (``setDoubleValue``)."""
    sig = types.boolean(types.uint64, types.uint64, types.float64)

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        f = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(8), [ptr, ir.DoubleType()]).as_pointer())
        r = builder.call(f, [builder.inttoptr(args[1], ptr), args[2]])
        return builder.icmp_unsigned("!=", r, ir.Constant(ir.IntType(8), 0))

    return sig, codegen


@njit(cache=True)
def _steps(run_fn, get_fn, fdm, nodes, out, i0, n):
    """``n`` calls of Run, each followed by the reads of ``nodes`` into row ``i0 + k`` of ``out``."""
    for i in range(i0, i0 + n):
        _call_run(run_fn, fdm)
        for j in range(nodes.size):
            out[i, j] = _call_get(get_fn, nodes[j])


@njit(cache=True)
def _reads(get_fn, nodes, out):
    for j in range(nodes.size):
        out[j] = _call_get(get_fn, nodes[j])


class NativeStepper:
    """The compiled step loop of one ``FGFDMExec`` and its sample nodes (keeps both alive)."""

    def __init__(self, fdm, nodes, layout: Layout, run_fn: int, get_fn: int, set_fn: int, fdm_ptr: int):
        self._fdm = fdm
        self._layout = layout
        self._held = list(nodes)  # the wrappers whose C++ nodes the pointers name stay alive
        self.run_fn, self.get_fn, self.set_fn, self.fdm_ptr = run_fn, get_fn, set_fn, fdm_ptr
        self.node_ptrs = self.pointers(nodes)

    def pointers(self, nodes) -> np.ndarray:
        """The C++ pointers of ``FGPropertyNode`` wrappers, each checked by reading it (kept
        alive with this stepper). Raises ValueError for one that does not check out."""
        nodes = list(nodes)
        if any(type(n).__basicsize__ != self._layout.node_size for n in nodes):
            raise ValueError("not property nodes of the known layout")
        ptrs = np.array([_pointer_at(n, self._layout.node_ptr) for n in nodes], dtype=np.uint64)
        if not ptrs.all():
            raise ValueError("a property node without its C++ node")
        got = np.empty(ptrs.size)
        _reads(self.get_fn, ptrs, got)
        if not np.array_equal(got, np.array([n.get_double_value() for n in nodes]), equal_nan=True):
            raise ValueError("property nodes read through their pointers disagree with the binding")
        self._held.extend(nodes)
        return ptrs

    def run_into(self, out: np.ndarray, i0: int, n: int) -> None:
        """Step ``n`` times, the rows into ``out[i0 : i0 + n]`` (C-contiguous float64, width of the nodes)."""
        _steps(self.run_fn, self.get_fn, self.fdm_ptr, self.node_ptrs, out, i0, n)


def _pointer_at(obj, offset: int) -> int:
    return ctypes.c_void_p.from_address(id(obj) + offset).value or 0


def native_stepper(fdm, nodes, jsbsim_module=None) -> NativeStepper | None:
    """The compiled step loop for ``fdm`` (a loaded ``jsbsim.FGFDMExec``) reading ``nodes``
    (``FGPropertyNode`` objects), or None when this jsbsim's layout is not known or does not
    check out (see the module's docstring)."""
    if os.environ.get(ENV, "1").strip() == "0":
        return None
    if jsbsim_module is None:
        import jsbsim as jsbsim_module
    layout = KNOWN_LAYOUTS.get(getattr(jsbsim_module, "__version__", ""))
    if layout is None or not sys.platform.startswith("linux") or ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    if type(fdm).__basicsize__ != layout.exec_size:
        return None
    so = getattr(sys.modules.get(type(fdm).__module__), "__file__", None)
    if not so:
        return None
    try:
        lib = ctypes.CDLL(so)
        fns = [ctypes.cast(lib[name], ctypes.c_void_p).value for name in (layout.run_symbol, layout.get_symbol, layout.set_symbol)]
    except (OSError, AttributeError):
        return None
    ptrs = {_pointer_at(fdm, off) for off in layout.exec_ptrs}
    fdm_ptr = ptrs.pop() if len(ptrs) == 1 else 0
    if not (all(fns) and fdm_ptr):
        return None
    try:
        # every node read through its pointer must give what the binding reads, bit for bit
        return NativeStepper(fdm, nodes, layout, *fns, fdm_ptr)
    except ValueError:
        return None
