"""One source, two paths: the compiled inner loop.

A *kernel module* holds the numerical core of a plant or a law as plain functions written in
the subset of Python and NumPy that numba compiles (arrays, floats, loops; no objects). Each
such module is used twice, from the same file:

- **the Python path**: the module as imported, its functions run by the interpreter, with the
  rigid-body terms from Pinocchio and the surface from its own ``evaluate``;
- **the compiled path**: :func:`compiled` loads the same file again as a second module in
  which every function marked :func:`kernel` is compiled by numba (nopython mode, cached on
  disk), with the rigid-body terms from :mod:`coforce.models.rbd` (compiled algorithms,
  tested against Pinocchio) and the built-in surfaces' kernels.

A module tells which path it is in by ``COMPILED = globals().get("__coforce_compiled__",
False)`` and binds its backends (``rb_*`` and ``surface_terms``) accordingly, so a law or a
plant is written once and its two paths differ only in who computes H, C, G and J.
``tests/test_compiled.py`` runs the shipped scenarios both ways and compares every logged
signal.

Why numba (chosen): the per-sample cost was Python's, not the dynamics' (each Pinocchio call
is 1-3 µs, the Python around the calls several times that); numba compiles the same NumPy
code the Python path runs, so there is one source per law and plant. Pinocchio's functions
cannot be called from compiled code, hence the compiled rigid-body algorithms.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
from types import ModuleType

__all__ = ["kernel", "compiled", "available", "why_unavailable", "inner_loop_of", "BACKENDS"]

#: the values of a scenario's ``[sim] inner_loop``
BACKENDS = ("auto", "compiled", "python")

_lock = threading.RLock()  # a twin imports the twins of its own kernels
_twins: dict[str, ModuleType] = {}


def kernel(fn=None, *, inline: bool = False):
    """Mark a function of a kernel module: compiled (numba ``njit``, cached) in the module's
    compiled twin, left as it is in the module itself. ``@kernel(inline=True)``: a small
    helper (a product, a test) inlined into its callers in the twin, which saves a call and
    lets the compiler keep its temporaries out of memory (measured: the arm's 1 ms sample
    ~6 % cheaper)."""
    if fn is None:
        return lambda f: kernel(f, inline=inline)
    if fn.__globals__.get("__coforce_compiled__", False):
        import numba

        extra = {"inline": "always"} if inline else {}
        return numba.njit(cache=True, nogil=True, error_model="numpy", **extra)(fn)
    return fn


def why_unavailable() -> str | None:
    """None when the compiled path can run here; otherwise why not (one line)."""
    if os.environ.get("COFORCE_INNER_LOOP", "") == "python":
        return "COFORCE_INNER_LOOP=python is set"
    try:
        import numba  # noqa: F401
    except ImportError:
        return "numba is not installed (pip install numba)"
    return None


def available() -> bool:
    return why_unavailable() is None


def compiled(module_name: str) -> ModuleType:
    """The compiled twin of the kernel module ``module_name`` (loaded once per process)."""
    with _lock:
        twin = _twins.get(module_name)
        if twin is not None:
            return twin
        spec = importlib.util.find_spec(module_name)
        if spec is None or spec.origin is None:
            raise ImportError(f"no module {module_name}")
        name = module_name + "_compiled"
        tspec = importlib.util.spec_from_file_location(name, spec.origin)
        twin = importlib.util.module_from_spec(tspec)
        twin.__dict__["__coforce_compiled__"] = True
        sys.modules[name] = twin  # numba resolves the module of a compiled function by name
        try:
            tspec.loader.exec_module(twin)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        _twins[module_name] = twin
        return twin


def inner_loop_of(plant, controller) -> dict:
    """For a run's ``meta.json``: which path the plant and the law(s) ran ("compiled" or
    "python", for each that has a ``compiled`` attribute) and, on the Python path, why."""
    out = {}
    for who, obj in (("plant", plant), ("controller", controller)):
        if hasattr(obj, "compiled"):
            out[who] = "compiled" if obj.compiled else "python"
            if not obj.compiled:
                out[f"{who}_why_python"] = obj.why_python
    return out
