"""Process-wide JAX settings for entry points: precision and the persistent compilation cache.

Call `configure()` before the first JAX computation. The cache lives in
$JAX_COMPILATION_CACHE_DIR, else <repo>/.cache/jax inside a checkout, else ~/.cache/nnod/jax,
so a second start of any node or tool skips compilation.
"""
from __future__ import annotations

import os
import pathlib
import sys


def cache_dir() -> pathlib.Path:
    env = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if env:
        return pathlib.Path(env)
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "Makefile").exists() and (parent / "src" / "race_sim").is_dir():
            return parent / ".cache" / "jax"
    return pathlib.Path.home() / ".cache" / "nnod" / "jax"


def configure(float64: bool = True) -> None:
    import jax  # here, not at the top: split_host must run before JAX is first imported

    jax.config.update("jax_enable_x64", float64)
    d = cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


COLLECTIVE_WAIT_S = 600  # s a host device may lag the others at a collective (split_host)


def configure_jax(float32: bool = False) -> str:
    """float64 unless float32, and the persistent compilation cache (`configure`, `cache_dir`:
    $JAX_COMPILATION_CACHE_DIR, else <repo>/.cache/jax, else ~/.cache/nnod/jax). Call before
    any JAX array is made (the track's dtype is fixed when it is loaded). Returns the folder."""
    configure(float64=not float32)
    return str(cache_dir())


def split_host(devices: int, straggle_s: int = COLLECTIVE_WAIT_S) -> None:
    """Expose the CPU as `devices` XLA host devices (XLA_FLAGS
    --xla_force_host_platform_device_count), so that data-parallel code (`nnod-train`'s
    sharded step) runs one shard per core. Does nothing once jax is imported (the flag is
    read when JAX starts; setting it later would only leak into child processes) or when
    XLA_FLAGS already sets it; accelerators are unaffected (it sizes the host platform only).
    A device thread may reach a collective up to `straggle_s` s after the others (XLA:CPU
    otherwise aborts the process after 20 + 40 s, which a loaded 2-core machine exceeds)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if devices > 1 and "xla_force_host_platform_device_count" not in flags and "jax" not in sys.modules:
        wait = "" if "xla_cpu_collective_call" in flags else (
            f" --xla_cpu_collective_call_warn_stuck_timeout_seconds={min(120, straggle_s)}"
            f" --xla_cpu_collective_call_terminate_timeout_seconds={straggle_s}")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}{wait}".strip()
