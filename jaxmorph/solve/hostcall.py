"""Host (NumPy) functions called from compiled JAX code as XLA FFI custom calls.

Why not ``jax.pure_callback``: JAX does not store a program that contains a host callback in
the persistent compilation cache (it logs "Not writing persistent cache entry ... because it
uses host callbacks"), so every process traced *and compiled* each Newton solve again — 4–12 s
per process on the coarse stomach, paid by every CLI run and every sweep worker. A custom call
names its target by a string and carries a string attribute (``key``: which pattern and solver),
so the program that calls it is an ordinary XLA program that the cache stores and reloads.

The target is a :mod:`ctypes` function implementing the XLA FFI C API (``xla/ffi/api/c_api.h``,
API version 0.x: call frame → argument/result buffers → attributes), registered once per process
with :func:`jax.ffi.register_ffi_target`; it calls the Python function registered under that
target name. No compiler is needed at install time.

A Python exception inside the host function is returned to XLA as an FFI error whose message
carries the formatted traceback, so the caller sees a ``JaxRuntimeError`` naming the exception
(as with ``pure_callback``), never a silently unfilled output.
"""

from __future__ import annotations

import ctypes as C
import threading
import traceback
from typing import Callable, Sequence

import jax
import numpy as np

__all__ = ["register", "call"]


class _ExtBase(C.Structure):
    pass


_ExtBase._fields_ = [("struct_size", C.c_size_t), ("type", C.c_int), ("next", C.POINTER(_ExtBase))]


class _ApiVersion(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p),
                ("major", C.c_int), ("minor", C.c_int)]


class _Metadata(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("api_version", _ApiVersion), ("traits", C.c_uint32)]


class _MetadataExt(C.Structure):
    _fields_ = [("base", _ExtBase), ("metadata", C.POINTER(_Metadata))]


class _Buffer(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p), ("dtype", C.c_int),
                ("data", C.c_void_p), ("rank", C.c_int64), ("dims", C.POINTER(C.c_int64))]


class _List(C.Structure):  # XLA_FFI_Args and XLA_FFI_Rets have one layout
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p), ("size", C.c_int64),
                ("types", C.POINTER(C.c_int)), ("items", C.POINTER(C.c_void_p))]


class _ByteSpan(C.Structure):
    _fields_ = [("ptr", C.c_void_p), ("len", C.c_size_t)]


class _Attrs(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p), ("size", C.c_int64),
                ("types", C.POINTER(C.c_int)), ("names", C.POINTER(C.POINTER(_ByteSpan))),
                ("attrs", C.POINTER(C.c_void_p))]


class _CallFrame(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.POINTER(_ExtBase)),
                ("api", C.c_void_p), ("ctx", C.c_void_p), ("stage", C.c_int),
                ("args", _List), ("rets", _List), ("attrs", _Attrs), ("future", C.c_void_p)]


class _ErrorCreateArgs(C.Structure):
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p),
                ("message", C.c_char_p), ("errc", C.c_int)]


_ERROR_CREATE = C.CFUNCTYPE(C.c_void_p, C.POINTER(_ErrorCreateArgs))


class _ApiHead(C.Structure):  # the first fields of XLA_FFI_Api
    _fields_ = [("struct_size", C.c_size_t), ("extension_start", C.c_void_p),
                ("api_version", _ApiVersion), ("internal_api", C.c_void_p),
                ("error_create", _ERROR_CREATE)]


_EXTENSION_METADATA = 1
_STAGE_EXECUTE = 3
_ATTR_STRING = 4
_ERRC_UNKNOWN = 2
_DTYPES = {1: np.bool_, 2: np.int8, 3: np.int16, 4: np.int32, 5: np.int64, 6: np.uint8, 7: np.uint16,
           8: np.uint32, 9: np.uint64, 10: np.float16, 11: np.float32, 12: np.float64}

_HANDLER = C.CFUNCTYPE(C.c_void_p, C.POINTER(_CallFrame))
_capsule_new = C.pythonapi.PyCapsule_New
_capsule_new.restype = C.py_object
_capsule_new.argtypes = [C.c_void_p, C.c_char_p, C.c_void_p]

#: target name → (host function, the ctypes handler: kept alive for the life of the process)
_TARGETS: dict[str, tuple[Callable, object]] = {}
_LOCK = threading.Lock()
#: set by :func:`request_stop` (the CLI's SIGINT/SIGTERM handler): every later host call fails at
#: once, so a computation in flight ends within one call instead of running on beside an exiting
#: interpreter
_STOP = threading.Event()
_SIGNAL: dict = {"num": None}
#: threads executing a host call right now: a signal handler must not raise inside one (ctypes
#: would swallow the exception and hand XLA a broken return value)
_IN_CALL: set = set()


def request_stop(signum: int | None = None) -> None:
    """Make every host call from now on fail with "interrupted" (a signal arrived); the one in
    progress, if any, fails when it returns."""
    _SIGNAL["num"] = signum if signum is not None else _SIGNAL["num"]
    _STOP.set()


def stop_requested() -> int | None:
    """The signal number given to :func:`request_stop` (0 if none was given), or None."""
    return (_SIGNAL["num"] or 0) if _STOP.is_set() else None


def in_host_call(thread_id: int) -> bool:
    return thread_id in _IN_CALL


def _array(ptr: int) -> np.ndarray:
    """A NumPy view of an XLA_FFI_Buffer (no copy)."""
    b = C.cast(ptr, C.POINTER(_Buffer)).contents
    shape = tuple(int(b.dims[i]) for i in range(b.rank))
    dtype = np.dtype(_DTYPES[b.dtype])
    size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if size == 0:
        return np.zeros(shape, dtype)
    raw = (C.c_char * size).from_address(b.data)
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


def _attrs(frame: _CallFrame) -> dict[str, str]:
    out = {}
    a = frame.attrs
    for i in range(a.size):
        if a.types[i] != _ATTR_STRING:
            continue
        name = a.names[i].contents
        val = C.cast(a.attrs[i], C.POINTER(_ByteSpan)).contents
        out[C.string_at(name.ptr, name.len).decode()] = C.string_at(val.ptr, val.len).decode()
    return out


def _error(frame: _CallFrame, message: str) -> int:
    api = C.cast(frame.api, C.POINTER(_ApiHead)).contents
    args = _ErrorCreateArgs(C.sizeof(_ErrorCreateArgs), None, message.encode("utf-8", "replace"), _ERRC_UNKNOWN)
    return api.error_create(C.byref(args))


def _make_handler(fn: Callable) -> object:
    def handler(frame_ptr):
        frame = frame_ptr.contents
        ext = frame.extension_start
        if ext and ext.contents.type == _EXTENSION_METADATA:  # XLA asks which API we speak
            md = C.cast(ext, C.POINTER(_MetadataExt)).contents.metadata.contents
            md.api_version.struct_size = C.sizeof(_ApiVersion)
            md.api_version.extension_start = None
            md.api_version.major, md.api_version.minor = 0, 1
            md.traits = 0
            return None
        me = threading.get_ident()
        _IN_CALL.add(me)
        try:
            if frame.stage != _STAGE_EXECUTE:
                return None
            if _STOP.is_set():
                return _error(frame, "interrupted: the run was stopped by a signal")
            # inputs are copied: XLA reuses its buffers, and a solver may keep what it was given
            args = [np.array(_array(frame.args.items[i])) for i in range(frame.args.size)]
            rets = [_array(frame.rets.items[i]) for i in range(frame.rets.size)]
            fn(args, rets, _attrs(frame))
            if _STOP.is_set():  # a signal arrived during this call: the computation stops here
                return _error(frame, "interrupted: the run was stopped by a signal")
            return None
        except BaseException as exc:  # noqa: BLE001 — every failure goes back to XLA as an error
            text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            return _error(frame, f"host call failed:\n{text}")
        finally:
            _IN_CALL.discard(me)

    return _HANDLER(handler)


def register(name: str, fn: Callable[[list, list, dict], None]) -> None:
    """Make ``fn(args, rets, attrs)`` the CPU target ``name``: ``args`` are NumPy copies of the
    inputs, ``rets`` writable views of the outputs (fill them in place), ``attrs`` the string
    attributes. Idempotent per name within a process."""
    with _LOCK:
        if name in _TARGETS:
            return
        h = _make_handler(fn)
        capsule = _capsule_new(C.cast(h, C.c_void_p), b"xla._CUSTOM_CALL_TARGET", None)
        jax.ffi.register_ffi_target(name, capsule, platform="cpu")
        _TARGETS[name] = (fn, h)


def call(name: str, results: Sequence[jax.ShapeDtypeStruct] | jax.ShapeDtypeStruct, *args,
         vmap_method: str = "sequential", has_side_effect: bool = False, **attrs: str):
    """Call the registered target ``name`` on ``args`` (JAX arrays) from traced code; ``attrs``
    are string attributes, part of the compiled program (and of its cache key)."""
    if name not in _TARGETS:
        raise KeyError(f"host call target {name!r} is not registered")
    f = jax.ffi.ffi_call(name, results, vmap_method=vmap_method, has_side_effect=has_side_effect)
    return f(*args, **{k: str(v) for k, v in attrs.items()})
