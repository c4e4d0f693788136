"""The 2-link closed form of :mod:`snake_rl.dynamics.numpy_arm`, compiled with Numba when it is installed.

Numba compiles the very functions of ``numpy_arm`` (its qdd bodies bound to ``math.sin`` /
``math.cos``, and its ``_step``) and, through :func:`compile_with`, the Gymnasium env's
transition: there is no second copy of the dynamics. One env step (16 qdd evaluations) then costs
one compiled call instead of 16 interpreted kernels. Compiled code is cached on disk
(``cache=True``, in ``__pycache__`` beside the sources or ``NUMBA_CACHE_DIR``), so only the first
process on a machine pays the compile time. Numba is optional (``pip install 'snake_rl[fast]'``;
the dev extras have it): without it :data:`AVAILABLE` is ``False`` and the Python-float kernels
run instead. Numba is imported on the first compile, not with this module.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
from typing import Callable

from snake_rl.dynamics import numpy_arm

#: whether the compiled path can be used
AVAILABLE = importlib.util.find_spec("numba") is not None

_COMPILED: dict[str, Callable] = {}
_OFF = [False]  # set by disabled(): the Python kernels for batch_step (benchmarks, checks)


def active() -> bool:
    """Whether ``SnakeDynamics(algorithm="closed_form")`` runs its rows compiled now."""
    return AVAILABLE and not _OFF[0]


@contextlib.contextmanager
def disabled():
    """Within the block, ``batch_step`` (``SnakeDynamics(algorithm="closed_form")``) runs the Python kernels."""
    old, _OFF[0] = _OFF[0], True
    try:
        yield
    finally:
        _OFF[0] = old


def _numba():
    if not AVAILABLE:
        raise RuntimeError("the compiled 2-link path needs numba: pip install 'snake_rl[fast]'")
    import numba

    return numba


def _code_digest(fn: Callable) -> hashlib._Hash:
    code = fn.__code__
    h = hashlib.sha1(code.co_code)
    h.update(repr((code.co_consts, code.co_names, code.co_varnames)).encode())
    return h


def compile_with(fn: Callable, name: str, **globals_: Callable) -> Callable:
    """``fn`` compiled (cached on disk) with its globals ``globals_`` replaced by compiled functions.

    Plain functions among ``globals_`` are compiled too. Compiled once per ``name`` in a process:
    ``name`` must identify ``fn`` and its bindings. Numba's on-disk cache is keyed by the name
    plus a digest of the code of ``fn`` and of every function it calls: Numba itself only checks
    the caller's source file, so an edit of a callee in another file (``numpy_arm``'s kernels
    under ``gym_numpy``'s transition) would otherwise load the old machine code.
    """
    if name not in _COMPILED:
        numba = _numba()
        jit = numba.njit(cache=True)
        bound, digest = {}, _code_digest(fn)
        for k in sorted(globals_):
            v = globals_[k]
            if not isinstance(v, numba.core.dispatcher.Dispatcher):
                sub = _code_digest(v).hexdigest()
                v = jit(numpy_arm.rebind(v, f"{v.__name__}_{sub[:12]}"))
                v.code_digest = sub
            digest.update(f"{k}={getattr(v, 'code_digest', None) or _code_digest(v.py_func).hexdigest()}".encode())
            bound[k] = v
        hexd = digest.hexdigest()
        compiled = jit(numpy_arm.rebind(fn, f"{name}_{hexd[:12]}", **bound))
        compiled.code_digest = hexd  # of its code and of everything it calls: a caller's digest includes it
        _COMPILED[name] = compiled
    return _COMPILED[name]


def stepper(kinematics: str) -> Callable:
    """Compiled ``step(q, qd, tau, P, h, substeps, rk4) -> (q, qd)`` for ``kinematics``.

    ``q``, ``qd``, ``tau``: tuples of 4 floats; ``P``: an :class:`~snake_rl.dynamics.numpy_arm.ArmModel`
    of floats. Raises ``RuntimeError`` when Numba is not installed.
    """
    if kinematics not in numpy_arm.BODIES:
        raise ValueError(f"kinematics must be one of {sorted(numpy_arm.BODIES)}, got {kinematics!r}")
    qdd = compile_with(numpy_arm.bind(kinematics), f"{kinematics}_qdd_numba", solve4=numpy_arm.solve4)
    return compile_with(numpy_arm._step, f"{kinematics}_step_numba", qdd=qdd)
