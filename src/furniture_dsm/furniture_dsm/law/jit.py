"""Compilation of the control-law kernels (numba), with a cache keyed by the law's source.

Every kernel of :mod:`furniture_dsm.law` is a small function compiled by :func:`njit`: numba's
``njit(cache=True)`` with numpy's error model (a division by zero gives inf or NaN, as numpy
does, instead of raising). Kernels that call kernels are compiled together, which is what makes
small per-equation functions as fast as one inlined loop.

The compiled code is cached on disk so that a new process (an agent node, a campaign worker)
loads it in a fraction of a second instead of compiling for several. numba invalidates a cached
function when its own file changes, not when a kernel it calls (in another file) does; the cache
directory is therefore keyed by a hash of every source file of the law, so an edit anywhere
starts a fresh cache. It is ``$FURNITURE_DSM_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME`` or
``~/.cache``, then ``furniture_dsm/numba-<hash>``. With a cold or unwritable cache everything
still works: the kernels compile on their first call (a few seconds in all).

``python -m furniture_dsm.law`` compiles every kernel into the cache (``scripts/_env.sh``
runs it once after installing, so that ten agent processes started together do not all compile).
"""

from __future__ import annotations

import hashlib
import os
import sys
import time
from pathlib import Path

import numba

__all__ = ["njit", "vectorize", "cache_dir", "source_hash", "warm"]

_LAW_DIR = Path(__file__).resolve().parent


def source_hash() -> str:
    """A hash of every ``.py`` file of the law package (and numba's version)."""
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(_LAW_DIR.rglob("*.py")):
        h.update(path.relative_to(_LAW_DIR).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where the compiled kernels are cached (see the module docstring)."""
    root = os.environ.get("FURNITURE_DSM_CACHE_DIR")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "furniture_dsm")
    # keyed by the sources and by this checkout's path: numba also checks each file's modification time,
    # so two checkouts of the same sources would keep overwriting each other's entries
    where = hashlib.sha256(str(_LAW_DIR).encode()).hexdigest()[:8]
    return Path(root) / f"numba-{source_hash()}-{where}"


_CACHE_DIR = str(cache_dir())


def njit(fn=None, **options):
    """``numba.njit(cache=True, error_model="numpy")`` into this package's cache directory.

    Used bare (``@njit``) or with numba options (``@njit(inline="always")``). The process-wide
    ``numba.config.CACHE_DIR`` is restored afterwards, so other users of numba are unaffected.
    """
    def decorate(f):
        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = _CACHE_DIR
        try:
            return numba.njit(cache=True, error_model="numpy", **options)(f)
        finally:
            numba.config.CACHE_DIR = previous
    return decorate(fn) if fn is not None else decorate


def vectorize(fn):
    """The scalar kernel ``fn`` as a numpy ufunc (broadcasting, any shape), compiled and cached like
    :func:`njit`: one source, callable from Python on arrays and on scalars alike."""
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = _CACHE_DIR
    try:
        return numba.vectorize(cache=True)(fn)
    finally:
        numba.config.CACHE_DIR = previous


def warm(stream=sys.stderr) -> float:
    """Compile (or load) every kernel by running each law once on a small scene; seconds taken."""
    t0 = time.perf_counter()
    from . import controller

    controller.warm_up()
    dt = time.perf_counter() - t0
    if stream is not None:
        print(f"furniture_dsm: control-law kernels ready in {dt:.1f} s ({_CACHE_DIR})", file=stream)
    return dt
