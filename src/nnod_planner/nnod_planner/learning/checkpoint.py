"""Checkpoints of trained models: model.msgpack (parameters) + model.json (sidecar).

`save_checkpoint` writes <out>/<name>.msgpack (flax.serialization.to_bytes; msgpack, never
pickle) and <name>.json (the sidecar: format, version, model kind, network and game config,
normalisation stats, sha256 of the parameter file, dataset and training summary), both
atomically. `load_checkpoint(path)` reads them back (a folder or either file) and raises
CheckpointError (a ValueError) naming the problem for a missing, corrupt or mismatched file.
"""
from __future__ import annotations
# JAX and flax are imported inside the functions that use them: nnod-train's main() sets JAX's
# precision and cache (race_sim.jax_setup.configure) before the first JAX import.

import hashlib
import json
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

FORMAT = "nnod-checkpoint"
VERSION = 3  # 3: bounded opinion -> weight map, opinions carried, eta of the current state


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or not the model it claims."""


class Checkpoint(NamedTuple):
    kind: str
    params: dict
    config: dict  # the sidecar
    path: Path

    def predictor(self):
        from .networks import Norm, make_predictor

        c = self.config
        return make_predictor(self.kind, c["n_cars"], tuple(c["hidden"]),
                              Norm(np.asarray(c["norm"]["feature_mean"]), np.asarray(c["norm"]["feature_std"])),
                              int(c.get("modes", 1)), bool(c.get("feedforward", False)),
                              str(c.get("nod_prior", "game")))

    def game(self):
        """The racing game of the inverse game it was trained with (None for e2e_bc)."""
        from .inverse_game import game_for

        if self.kind == "e2e_bc":
            return None
        g = self.config["game"]
        return game_for(self.kind, self.config["n_cars"], g["horizon"], g["max_iter"], g["tol"], g.get("dt", 0.1))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_checkpoint(out: Path | str, kind: str, params, sidecar: dict, name: str = "model") -> Path:
    """Write <out>/<name>.msgpack and <name>.json (sidecar + format, kind, sha256)."""
    from flax import serialization

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = serialization.to_bytes(params)
    side = dict(sidecar, format=FORMAT, version=VERSION, model=kind, sha256=_sha256(data),
                params_file=f"{name}.msgpack")
    _atomic_write(out / f"{name}.msgpack", data)
    _atomic_write(out / f"{name}.json", json.dumps(side, indent=1, sort_keys=True).encode())
    return out / f"{name}.msgpack"


def _paths(path: Path) -> tuple[Path, Path]:
    path = Path(path)
    if path.is_dir():
        return path / "model.msgpack", path / "model.json"
    if path.suffix == ".json":
        return path.with_suffix(".msgpack"), path
    return path, path.with_suffix(".json")


def _template(kind: str, n_cars: int, hidden, modes: int = 1, feedforward: bool = False) -> dict:
    import jax

    from .networks import make_predictor

    pred = make_predictor(kind, n_cars, hidden, modes=modes, feedforward=feedforward)
    return jax.eval_shape(pred.init, jax.random.PRNGKey(0))


def _match(template, restored, where="") -> None:
    """Same nested keys and leaf shapes, else CheckpointError naming the first difference."""
    if isinstance(template, dict):
        if not isinstance(restored, dict):
            raise CheckpointError(f"parameters at '{where or '/'}' are not a mapping")
        missing = sorted(set(template) - set(restored))
        extra = sorted(set(restored) - set(template))
        if missing or extra:
            raise CheckpointError(f"parameters at '{where or '/'}' do not match the model: missing {missing}, "
                                  f"unexpected {extra}")
        for k in template:
            _match(template[k], restored[k], f"{where}/{k}")
        return
    shape = tuple(np.shape(restored))
    if shape != tuple(template.shape):
        raise CheckpointError(f"parameter {where} has shape {list(shape)}, the model needs {list(template.shape)}")


def load_checkpoint(path: Path | str, kind: str | None = None) -> Checkpoint:
    """Read a checkpoint (folder, .msgpack or .json). `kind`, if given, must match.
    Raises CheckpointError for missing, corrupt (sha256, msgpack) or mismatched files."""
    import jax.numpy as jnp
    from flax import serialization

    from .networks import MODEL_KINDS

    mp_path, js_path = _paths(Path(path))
    for p in (mp_path, js_path):
        if not p.is_file():
            raise CheckpointError(f"checkpoint file missing: {p}")
    try:
        side = json.loads(js_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{js_path}: sidecar is not valid JSON ({exc})") from None
    if not isinstance(side, dict) or side.get("format") != FORMAT:
        raise CheckpointError(f"{js_path}: not an {FORMAT} sidecar")
    if side.get("version") != VERSION:
        raise CheckpointError(f"{js_path}: version {side.get('version')}, this code reads {VERSION}")
    got = side.get("model")
    if got not in MODEL_KINDS:
        raise CheckpointError(f"{js_path}: unknown model kind {got!r}")
    if kind is not None and got != kind:
        raise CheckpointError(f"{mp_path} is a {got} checkpoint, not {kind}")
    data = mp_path.read_bytes()
    if _sha256(data) != side.get("sha256"):
        raise CheckpointError(f"{mp_path}: sha256 does not match its sidecar: the file is corrupt or "
                              f"was replaced")
    try:
        raw = serialization.msgpack_restore(data)
    except Exception as exc:  # msgpack raises several types
        raise CheckpointError(f"{mp_path}: not a msgpack parameter file ({type(exc).__name__}: {exc})") from None
    try:
        template = _template(got, int(side["n_cars"]), tuple(side["hidden"]), int(side.get("modes", 1)),
                             bool(side.get("feedforward", False)))
        from .networks import check_nod_prior

        check_nod_prior(got, side.get("nod_prior", "game"))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{js_path}: bad model config ({exc})") from None
    _match(template, raw)
    params = __import__("jax").tree_util.tree_map(lambda t, a: jnp.asarray(a, t.dtype), template, raw)
    return Checkpoint(got, params, side, mp_path)
