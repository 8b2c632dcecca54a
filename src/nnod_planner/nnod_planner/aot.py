"""Start-up without re-tracing: jitted entry points stored as `jax.export` artefacts.

The persistent compilation cache (race_sim.jax_setup) skips XLA compilation on a second start,
but every start still traces and lowers the Python solve (~1 s for the ILQ game). `aot_jit`
wraps a function like `jax.jit`; on its first top-level call for given argument types it loads
the serialised StableHLO of that exact call (`jax.export`) from <cache dir>/export/, or exports
and stores it, then runs it through `jax.jit(exported.call)`, whose compile the persistent
cache serves. An artefact's key covers the function name, its static arguments, the argument
types and tree, the JAX version and a hash of every source file of race_sim and nnod_planner,
so a code change never reuses a stale artefact.

Calls under a trace (inside another jit, vmap or grad) use the plain `jax.jit` function, as do
all calls when the compilation cache is not configured or NNOD_AOT=0 is set. A corrupt or unreadable artefact is
replaced. Artefacts are written atomically (tmp file + rename).
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import os
import pathlib
from typing import Callable, Sequence

import jax
import numpy as np
from race_sim.track import Track

from .costs import CostParams, GameArgs
from .ilq_game import GameSolution
from .nod import NODParams

_PKGS = ("race_sim", "nnod_planner")


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """sha256 of the source files of race_sim and nnod_planner (path and content)."""
    h = hashlib.sha256()
    for name in _PKGS:
        root = pathlib.Path(importlib.import_module(name).__file__).resolve().parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def register_pytrees(*classes) -> None:
    """Make NamedTuple pytrees serialisable in an artefact's in/out trees. The solver's types
    are registered here; a module whose types enter an artefact (e.g. the planner step's
    Memory, StepArgs, StepInfo) registers them at import, so this module imports none of its
    users (racing_game imports aot_jit)."""
    for cls in classes:
        if cls not in _REGISTERED:
            jax.export.register_namedtuple_serialization(cls, serialized_name=f"{cls.__module__}.{cls.__qualname__}")
            _REGISTERED.add(cls)


_REGISTERED: set = set()
register_pytrees(Track, CostParams, GameArgs, GameSolution, NODParams)


def _export_dir() -> pathlib.Path | None:
    if os.environ.get("NNOD_AOT", "1") == "0":  # NNOD_AOT=0: plain jax.jit everywhere
        return None
    d = jax.config.jax_compilation_cache_dir
    return pathlib.Path(d) / "export" if d else None


def _signature(dyn) -> str:
    leaves, tree = jax.tree_util.tree_flatten(dyn)
    return f"{tree}|" + ",".join(str(jax.typeof(x)) for x in leaves)


def _is_weak(x) -> bool:
    return getattr(x, "weak_type", not hasattr(x, "dtype"))


def _strong(x):
    """x as a strong-typed (numpy) value: a weak-typed input (a Python scalar, or an output of
    an earlier call) would otherwise give another signature for the same computation. numpy,
    not a JAX op: this runs on every call for the Python floats of e.g. CostParams."""
    if not _is_weak(x):
        return x
    if not hasattr(x, "dtype"):
        return _scalar(type(x), x, jax.config.jax_enable_x64)
    return np.asarray(x, dtype=x.dtype)


@functools.lru_cache(maxsize=4096)
def _scalar(kind, value, x64):
    a = np.asarray(value, dtype=jax.dtypes.canonicalize_dtype(kind))
    a.setflags(write=False)
    return a


def _load_or_export(path: pathlib.Path, fun: Callable, dyn) -> Callable:
    exp = None
    if path.is_file():
        try:
            exp = jax.export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # noqa: BLE001 - corrupt artefact: export again
            exp = None
    if exp is None:
        exp = jax.export.export(jax.jit(fun))(*dyn)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        try:
            tmp.write_bytes(exp.serialize())
            os.replace(tmp, path)
        except OSError:  # read-only cache: run the export, keep nothing
            tmp.unlink(missing_ok=True)
    # Compiled once for this signature (the persistent cache serves the XLA compile): a jitted
    # wrapper would retrace (and recompile) when only the inputs' commitment differs.
    return jax.jit(exp.call).lower(*dyn).compile()


def aot_jit(fun: Callable, name: str, static_argnums: Sequence[int] = (), key: str = "") -> Callable:
    """`jax.jit(fun, static_argnums)` that stores and reuses a jax.export artefact per call
    signature (module docstring). Static arguments must be hashable and have a stable repr;
    `key` must name everything else `fun` closes over (e.g. the game and a checkpoint hash)."""
    static_argnums = tuple(static_argnums)
    jitted = jax.jit(fun, static_argnums=static_argnums)
    calls: dict = {}

    @functools.wraps(fun)
    def wrapper(*args):
        static = tuple(args[i] for i in static_argnums)
        dyn = tuple(a for i, a in enumerate(args) if i not in static_argnums)
        root = _export_dir()
        leaves, tree = jax.tree_util.tree_flatten(dyn)
        if root is None or any(isinstance(x, jax.core.Tracer) for x in leaves):
            return jitted(*args)
        # The hot path (every planner cycle) is this cheap key; the artefact key is built once.
        fast = (static, tree, tuple((getattr(x, "shape", ()), getattr(x, "dtype", type(x)), _is_weak(x))
                                    for x in leaves))
        f = calls.get(fast)
        if f is None:
            dyn = jax.tree_util.tree_map(_strong, dyn)
            sig = _signature(dyn)
            full_key = "\n".join([name, key, repr(static), sig, jax.__version__, str(jax.config.jax_enable_x64),
                                  code_hash()])
            path = root / f"{name}-{hashlib.sha256(full_key.encode()).hexdigest()[:24]}.jaxexp"

            def bound(*d):
                it = iter(d)
                full = [static[static_argnums.index(i)] if i in static_argnums else next(it)
                        for i in range(len(args))]
                return fun(*full)

            f = calls[fast] = _load_or_export(path, bound, dyn)
        if any(_is_weak(x) for x in leaves):
            dyn = jax.tree_util.tree_unflatten(tree, [_strong(x) for x in leaves])
        return f(*dyn)

    wrapper.jitted = jitted
    return wrapper
