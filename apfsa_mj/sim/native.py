"""Calls into MuJoCo's C library from compiled (numba) code.

The compiled control steps (:mod:`apfsa_mj.sim.control_segment`) and the compiled lidar
(:mod:`apfsa_mj.sim.lidar`) call ``mj_step``, ``mj_getState``, ``mj_setState`` and
``mj_multiRay`` without a round trip through the Python bindings. They call the very
library the bindings load, at addresses read here (:func:`function_addresses`), and
through numba intrinsics that take the address as an argument (:func:`intrinsics`), so
that the kernels stay in numba's on-disk cache from one process to the next (a ctypes
function would be a dynamic global).
"""

from __future__ import annotations

import ctypes
import os
from typing import Any

from apfsa_mj.sim._mujoco import mujoco

__all__ = ["function_addresses", "intrinsics"]

_CACHE: dict[Any, Any] = {}


def function_addresses(*names: str) -> tuple[int, ...] | None:
    """Addresses of the C functions ``names`` in the loaded MuJoCo library.

    The shared library in the ``mujoco`` package's folder is the one its bindings load
    (``dlopen`` of the same file returns the loaded library). None when there is no such
    file, or when the process has mapped another MuJoCo library besides it (read from
    ``/proc/self/maps`` where there is one): compiled code must call the very library
    whose warning handler and data the bindings use.
    """
    if names in _CACHE:
        cached: tuple[int, ...] | None = _CACHE[names]
        return cached
    folder = os.path.dirname(mujoco.__file__)
    found: tuple[int, ...] | None = None
    library_names = sorted(n for n in os.listdir(folder) if n.startswith("libmujoco.so"))
    if library_names:
        path = os.path.join(folder, library_names[-1])
        library = ctypes.CDLL(path)
        loaded = _mapped_mujoco_libraries()
        if loaded is None or loaded == {os.path.realpath(path)}:
            found = tuple(
                int(ctypes.cast(getattr(library, name), ctypes.c_void_p).value or 0)
                for name in names
            )
    _CACHE[names] = found
    return found


def forget() -> None:
    """Forget the addresses found (read again at the next :func:`function_addresses`)."""
    for key in [k for k in _CACHE if k != "intrinsics"]:
        del _CACHE[key]


def _mapped_mujoco_libraries() -> set[str] | None:
    """The MuJoCo shared libraries this process has mapped (None: cannot tell)."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            lines = maps.read().splitlines()
    except OSError:
        return None
    paths = (fields[5] for fields in (line.split(None, 5) for line in lines) if len(fields) == 6)
    return {os.path.realpath(p) for p in paths if os.path.basename(p).startswith("libmujoco.so")}


def intrinsics() -> dict[str, Any] | None:
    """Numba intrinsics that call a C function of MuJoCo at an address (None: no numba).

    ``call_step(fn, m, d)``
        ``mj_step(m, d)``.
    ``get_state(fn, m, d, state, sig)``, ``set_state(...)``
        ``mj_getState`` / ``mj_setState`` (the same C signature).
    ``call_multiray(fn, m, d, pnt, vec, geomgroup, bodyexclude, geomid, dist, nray, cutoff)``
        ``mj_multiRay(m, d, pnt, vec, geomgroup, 1, bodyexclude, geomid, dist, NULL,
        nray, cutoff)``: static geoms included, no normals.

    ``fn`` is the function's address, ``m`` and ``d`` the ``mjModel*`` and ``mjData*``
    (the bindings' ``_address``), as int64; arrays are passed by their data pointers.
    """
    if "intrinsics" in _CACHE:
        cached: dict[str, Any] | None = _CACHE["intrinsics"]
        return cached
    _CACHE["intrinsics"] = found = _build_intrinsics()
    return found


def _build_intrinsics() -> dict[str, Any] | None:
    try:
        from llvmlite import ir
        from numba import types
        from numba.extending import intrinsic
    except ImportError:
        return None
    pointer = ir.IntType(8).as_pointer()
    double = ir.DoubleType().as_pointer()
    int32 = ir.IntType(32)

    def data_of(context: Any, builder: Any, array_type: Any, value: Any, to: Any) -> Any:
        array = context.make_array(array_type)(context, builder, value)
        return builder.bitcast(array.data, to)

    @intrinsic
    def call_step(typingctx: Any, fn: Any, m: Any, d: Any) -> Any:
        """``mj_step(m, d)`` at address ``fn``."""
        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            function = ir.FunctionType(ir.VoidType(), [pointer, pointer])
            target = builder.inttoptr(args[0], function.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], pointer),
                                  builder.inttoptr(args[2], pointer)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @intrinsic
    def call_state(typingctx: Any, fn: Any, m: Any, d: Any, state: Any, sig: Any) -> Any:
        """``mj_getState(m, d, state, sig)`` or ``mj_setState`` (the same C signature)."""
        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            function = ir.FunctionType(ir.VoidType(), [pointer, pointer, double, int32])
            target = builder.inttoptr(args[0], function.as_pointer())
            builder.call(target, [
                builder.inttoptr(args[1], pointer),
                builder.inttoptr(args[2], pointer),
                data_of(context, builder, signature.args[3], args[3], double),
                builder.trunc(args[4], int32),
            ])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, state, types.int64), codegen

    @intrinsic
    def call_multiray(
        typingctx: Any, fn: Any, m: Any, d: Any, pnt: Any, vec: Any, geomgroup: Any,
        bodyexclude: Any, geomid: Any, dist: Any, nray: Any, cutoff: Any,
    ) -> Any:
        """``mj_multiRay`` at address ``fn`` (static geoms included, no normals)."""
        arrays = ((pnt, types.float64), (vec, types.float64), (geomgroup, types.uint8),
                  (geomid, types.int32), (dist, types.float64))
        if not all(isinstance(a, types.Array) and a.dtype == dtype and a.layout == "C"
                   for a, dtype in arrays):
            return None  # a typing error: C's pointers need these dtypes, contiguous

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            function = ir.FunctionType(ir.VoidType(), [
                pointer, pointer, double, double, pointer, ir.IntType(8), int32,
                int32.as_pointer(), double, double, int32, ir.DoubleType(),
            ])
            target = builder.inttoptr(args[0], function.as_pointer())
            a = signature.args
            builder.call(target, [
                builder.inttoptr(args[1], pointer),
                builder.inttoptr(args[2], pointer),
                data_of(context, builder, a[3], args[3], double),
                data_of(context, builder, a[4], args[4], double),
                data_of(context, builder, a[5], args[5], pointer),
                ir.Constant(ir.IntType(8), 1),  # flg_static
                builder.trunc(args[6], int32),
                data_of(context, builder, a[7], args[7], int32.as_pointer()),
                data_of(context, builder, a[8], args[8], double),
                ir.Constant(double, None),  # normal: NULL
                builder.trunc(args[9], int32),
                args[10],
            ])
            return context.get_dummy_value()

        return types.void(
            types.int64, types.int64, types.int64, pnt, vec, geomgroup, types.int64,
            geomid, dist, types.int64, types.float64,
        ), codegen

    return {"call_step": call_step, "get_state": call_state, "set_state": call_state,
            "call_multiray": call_multiray}
