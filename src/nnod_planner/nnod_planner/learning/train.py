"""nnod-train: fit Neural NOD, MLP-IG or E2E-BC to an nnod-collect dataset; checkpoints.

Example:
  nnod-train --model neural_nod --data bags/expert --out models/nnod --epochs 20 --seed 0

Windows of `--window` steps (every `--stride` ticks) are cut from the races; whole races are
held out for validation (`--val-frac`). A step of a game model's window is a plan step of
`--plan-dt` s (default: the dataset's, the demonstrators' plan step): with 0.2 s steps a window
samples every second recorded tick (`data.windows.make_windows`), so plan step j is compared
with tick 2 j, and the closed-loop selection races play the same step. Loss: the inverse game's masked Gaussian NLL
(`inverse_game`) for neural_nod and mlp_ig, the masked control MSE for e2e_bc. The game's
horizon is `--horizon` (default: the window); a longer horizon (e.g. the planners' 21 steps
with a 10-step window) plays the game the demonstrators played and compares its first
`--window` steps with the data (the remaining steps are masked). Optimiser: optax Adam after global-norm gradient clipping. Each epoch visits the
training windows in a seeded order (numpy default_rng([seed, epoch])), so a resumed run
continues exactly where it stopped. Early stopping after `--patience` epochs without a better
validation loss; the best parameters are the checkpoint. `--weight-loss W` (game models) adds W x
the mean error of the ego's 4 slots at each window's first tick against the recorded
/ego/cost_weights (`inverse_game.weight_error`): with `--weight-target weights` the weights'
squared error, with `options` (neural_nod) the logistic loss of each carried opinion read as the
log-odds that its option is on, with `margin` (neural_nod) the hinge whose minimiser is the
committed branch; the validation loss is then that sum too.

Data parallel (`steps`): the batch axis is sharded over a 1-D mesh ('data') of `--devices`
devices, parameters and optimiser state are replicated, so the step equals the single-device
step (to rounding). The batch size is rounded down to a multiple of the device count. On a
CPU-only machine `nnod-train` splits the host into one XLA device per core (at most one per
window of a batch; `--devices 1` keeps one device, as the shipped checkpoints were trained).

Files in --out:
  model.msgpack  best parameters (`checkpoint.save_checkpoint`; msgpack, never pickle)
  model.json     sidecar: format, model kind, network and game config, normalisation stats,
                 sha256 of model.msgpack, dataset and training summary
  state.msgpack / state.json   last epoch's parameters, optimiser state and bookkeeping (--resume)
  history.json, curves.png     per-epoch training / validation loss
  round<k>.msgpack / .json     e2e_bc: the policy at the end of DAgger phase k (k = 0: the base
                 epochs), the one that raced round k + 1; a candidate of the closed-loop selection
  dagger_r<k>.npz              e2e_bc: round k's relabelled races (dagger.py)
`checkpoint.load_checkpoint(path)` reads model.msgpack + model.json (a folder or either file)
and raises CheckpointError (a ValueError) naming the problem for a missing, corrupt or
mismatched file.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from .checkpoint import CheckpointError, _atomic_write, _sha256, load_checkpoint, save_checkpoint
from .steps import host_devices, make_mesh, make_steps, padded_batches, to_window

RESUME_FREE = ("epochs", "patience", "devices", "select_races", "select_duration", "select_role")  # may change between a run and its --resume


class TrainConfig(NamedTuple):
    model: str = "neural_nod"
    hidden: tuple = (256,) * 5
    window: int = 10  # observed steps per window
    horizon: int = 21  # inverse-game horizon >= window (0 = window); the rest is masked (21: the planners')
    stride: int = 10
    batch: int = 16
    epochs: int = 20
    lr: float = 1e-3
    clip: float = 1.0
    seed: int = 0
    val_frac: float = 0.2
    patience: int = 5
    max_iter: int = 15  # forward ILQ iterations per solve (the planners' budget: train what is deployed)
    restarts: int = 1  # forward solves from the previous solution (inverse_game.forward_solve)
    warm_start: bool = False  # start each window's forward solve from its equilibrium of the last epoch (it drifts: off)
    tol: float = 5e-3  # the planners' convergence tolerance
    carry: int = 10  # neural_nod: ticks of carried opinions backpropagated into each window
    weight_decay: float = 0.0  # AdamW decoupled weight decay (regularisation)
    dagger_rounds: int = 0  # e2e_bc: DAgger rounds after the base epochs (dagger.py)
    dagger_races: int = 20  # races per DAgger round
    dagger_epochs: int = 10  # epochs per DAgger round
    select_races: int = 20  # closed-loop validation races of checkpoint selection (0: by loss only)
    select_duration: float = 20.0  # s
    select_role: str = "ego"  # the car the candidates drive in selection (select.py): "ego", or "rival" (bc_rival's E2E-BC)
    sigma_x: tuple = (0.5, 0.5, 0.05, 0.5)
    sigma_u: tuple = (1.0, 0.02)
    devices: int = 0  # 0 = all
    oversample: int = 1  # windows with the ego 0-20 m behind a rival appear this often per epoch (1 = off)
    modes: int = 1  # e2e_bc: control modes of a mixture head (networks.E2EBC; 1 = one mean, as before)
    feedforward: bool = False  # e2e_bc: steering relative to the racing line's feed-forward (networks.E2EBC)
    plan_dt: float = 0.0  # s per plan step of the inverse game and of selection (0: the dataset's, CollectConfig.plan_dt)
    weight_loss: float = 0.0  # game models: x the ego slots' error against /ego/cost_weights (0 = off)
    weight_target: str = "weights"  # that error: "weights" (squared), "options" / "margin" (neural_nod: logistic / hinge on z)
    nod_prior: str = "game"  # neural_nod: the untrained NOD (networks.NOD_PRIORS; "game" as before)


def split_episodes(n: int, val_frac: float, seed: int) -> tuple[list, list]:
    """Race indices (train, val); with one race, validation = training."""
    if n < 2 or val_frac <= 0:
        return list(range(n)), list(range(n))
    perm = np.random.default_rng(seed).permutation(n)
    n_val = min(n - 1, max(1, int(round(val_frac * n))))
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())


def plot_curves(history: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    tr = [h for h in history if h["train"] is not None]
    ax.plot([h["epoch"] for h in tr], [h["train"] for h in tr], "o-", label="training (mean over the epoch)")
    ax.plot([h["epoch"] for h in history], [h["val"] for h in history], "s-",
            label="validation (epoch 0: untrained)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (NLL per observed entry)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def train(data_dir: Path | str, out: Path | str, cfg: TrainConfig, resume: bool = False,
          progress: bool = True, max_windows: int | None = None) -> dict:
    """Train one model; returns the summary written to the sidecar."""
    import jax
    import optax
    from flax import serialization
    from jax.sharding import NamedSharding, PartitionSpec as P
    from tqdm import tqdm

    from race_sim.track import load_track

    from .inverse_game import Sigma, check_weight_target, game_for
    from .learned_policy import opinion_unroll
    from .networks import Norm, check_nod_prior, make_predictor, prior_params
    from .dagger import dagger_episodes
    from .data.bags import load_dataset
    from ..racing_game import timing_problem
    from .data.config import CollectConfig, cost_params, race_game
    from .data.windows import (concat_windows, epoch_order, filled_races, interacting, make_windows,
                               normalisation_stats, opinion_context, pad_windows, ticks_per_step)
    from .select import VAL_SEED, closed_loop_table, describe, select
    from .select import summary as selection_summary

    if cfg.oversample < 1:
        raise ValueError(f"oversample must be >= 1 (got {cfg.oversample})")
    if not np.isfinite(cfg.weight_loss) or cfg.weight_loss < 0 or (cfg.weight_loss > 0 and cfg.model == "e2e_bc"):
        raise ValueError(f"weight_loss must be >= 0, and 0 for e2e_bc, which has no weights (got {cfg.weight_loss})")
    check_weight_target(cfg.model, cfg.weight_target)
    if cfg.weight_target != "weights" and cfg.weight_loss <= 0:
        raise ValueError(f"weight_target {cfg.weight_target!r} is the error of the weight term: give weight_loss > 0")
    check_nod_prior(cfg.model, cfg.nod_prior)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest, episodes = load_dataset(data_dir)
    ccfg = CollectConfig.from_json(manifest["config"])
    track = load_track(ccfg.track)
    cost = cost_params(ccfg)
    n_cars = len(manifest["cars"])
    plan_dt = cfg.plan_dt or ccfg.plan_dt
    problem = timing_problem(plan_dt)
    if problem:
        raise ValueError(problem)
    # A game model's window step is a plan step (plan step j <-> recorded tick j * every); E2E-BC
    # acts every control period.
    every = 1 if cfg.model == "e2e_bc" else ticks_per_step(plan_dt)
    tr_ids, va_ids = split_episodes(len(episodes), cfg.val_frac, cfg.seed)
    w_tr = make_windows(episodes, cfg.window, cfg.stride, tr_ids, every)
    w_va = make_windows(episodes, cfg.window, cfg.window * every, va_ids, every)
    if max_windows:
        w_tr = w_tr.take(np.arange(min(max_windows, len(w_tr))))
        w_va = w_va.take(np.arange(min(max(1, max_windows // 4), len(w_va))))
    if cfg.weight_loss > 0 and not np.isfinite(w_tr.theta[:, 0, :4]).all(-1).any():
        raise ValueError(f"{data_dir}: no training window starts on a recorded /ego/cost_weights; "
                         f"--weight-loss needs a dataset recorded by nnod-collect")
    stats = normalisation_stats(w_tr, track, n_cars, cfg.model)
    horizon = max(cfg.horizon, cfg.window)
    if cfg.model != "e2e_bc":
        w_tr, w_va = pad_windows(w_tr, horizon), pad_windows(w_va, horizon)
    pred = make_predictor(cfg.model, n_cars, cfg.hidden, Norm(np.asarray(stats["feature_mean"]),
                                                              np.asarray(stats["feature_std"])), cfg.modes,
                          cfg.feedforward, cfg.nod_prior)
    game = None if cfg.model == "e2e_bc" else game_for(cfg.model, n_cars, horizon, cfg.max_iter, cfg.tol, plan_dt)
    sigma = Sigma(tuple(cfg.sigma_x), tuple(cfg.sigma_u))
    mesh = make_mesh(cfg.devices)
    n_dev = mesh.devices.size
    B = max(n_dev, (min(cfg.batch, len(w_tr)) // n_dev) * n_dev)
    tx = optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adamw(cfg.lr, weight_decay=cfg.weight_decay))
    train_step, eval_terms = make_steps(pred, game, cost, sigma, tx, mesh, cfg.restarts, cfg.weight_loss,
                                         cfg.weight_target)
    repl = NamedSharding(mesh, P())
    shard = NamedSharding(mesh, P("data"))
    track_d = jax.device_put(track, repl)

    params = pred.init(jax.random.PRNGKey(cfg.seed))
    opt_state = tx.init(params)
    cfg_json = json.loads(json.dumps(cfg._asdict()))
    state = dict(epoch=0, history=[], best_val=float("inf"), best_epoch=-1, bad_epochs=0)
    best = jax.device_get(params)  # host copies: the step donates its parameter buffers
    if resume and (out / "state.json").exists():
        st = json.loads((out / "state.json").read_text())
        # a key added to TrainConfig later reads as its default in an older state.json
        same = lambda c: {k: v for k, v in {**TrainConfig(model=cfg.model)._asdict(), **(c or {})}.items()
                          if k not in RESUME_FREE}
        if same(st.get("config")) != same(cfg_json) or st.get("data") != str(Path(data_dir).resolve()):
            raise CheckpointError(f"{out}/state.json was written by another configuration or dataset; "
                                  f"train into a new --out or drop --resume")
        blob = (out / "state.msgpack").read_bytes()
        if _sha256(blob) != st.get("sha256"):
            raise CheckpointError(f"{out}/state.msgpack: sha256 mismatch (corrupt)")
        restored = serialization.from_bytes({"params": params, "opt_state": opt_state, "best": params}, blob)
        params, opt_state, best = restored["params"], restored["opt_state"], jax.device_get(restored["best"])
        state = st["state"]
    params = jax.device_put(params, repl)
    opt_state = jax.device_put(opt_state, repl)

    extra = None  # [len(w_tr)] bool: the interaction windows (--oversample)

    # neural_nod: every window carries the opinions of the race before it (OpinionContext),
    # from the races unrolled with the current parameters (refreshed every epoch).
    carry = cfg.model == "neural_nod"
    if carry:
        races = filled_races(episodes, n_cars)  # [E, S+1, N, 4]
        unroll = jax.jit(lambda p: jax.vmap(lambda Q: opinion_unroll(pred, game, p, track, Q))(races))

    def put(b, Z=None):
        w = to_window(b, theta=cfg.weight_loss > 0)
        if Z is not None:
            w = w._replace(ctx=opinion_context(races, Z, b.episode, b.start, cfg.carry))
        return jax.device_put(w, shard)

    def evaluate(p, w):
        """The training objective on windows w: NLL per observed entry (+ the weight term)."""
        tot = np.zeros(4)
        Z = np.asarray(unroll(p)) if carry else None
        for b in padded_batches(w, B):
            terms = eval_terms(p, track_d, put(b, Z))
            tot[:len(terms)] += [float(t) for t in terms]
        return tot[0] / max(tot[1], 1.0) + cfg.weight_loss * tot[2] / max(tot[3], 1.0)

    sidecar_base = dict(
        n_cars=n_cars, hidden=list(cfg.hidden), modes=cfg.modes, feedforward=cfg.feedforward, nod_prior=cfg.nod_prior,
        cars=manifest["cars"], norm=stats,
        game=None if game is None else dict(horizon=game.horizon, max_iter=game.max_iter, tol=game.tol,
                                            opinion=game.opinion, dt=game.dt, restarts=cfg.restarts),
        cost=dict(v_scale=[ccfg.ego_v_scale, ccfg.rival_v_scale]), sigma=sigma._asdict(),
        train=dict(config=cfg_json, data=str(data_dir), dataset_seed=manifest["seed"],
                   races=len(episodes), train_races=tr_ids, val_races=va_ids,
                   train_windows=len(w_tr), val_windows=len(w_va), devices=n_dev, batch=B),
    )
    # Amortised warm start (cfg.warm_start, game models): each training window's forward solve
    # starts from its equilibrium of the previous epoch (host memory; cold again after --resume).
    warm = has_warm = None
    if cfg.warm_start and game is not None:
        warm = np.zeros((len(w_tr), horizon, n_cars, 2))
        has_warm = np.zeros(len(w_tr), bool)
    t_start = time.perf_counter()
    if not state["history"]:  # the untrained model's validation loss, for reference
        state["history"].append(dict(epoch=0, train=None, val=evaluate(params, w_va), seconds=0.0))
    # DAgger (e2e_bc): after the base epochs, `dagger_rounds` rounds of `dagger_epochs` epochs,
    # each on the windows so far plus the expert's relabelling of the states the current policy
    # visits (dagger.py); a round's episodes are kept in --out, so --resume continues.
    rounds = cfg.dagger_rounds if cfg.model == "e2e_bc" else 0
    total = cfg.epochs + rounds * cfg.dagger_epochs
    round_of = lambda ep: 0 if ep < cfg.epochs else 1 + (ep - cfg.epochs) // max(cfg.dagger_epochs, 1)
    have_rounds = 0
    epoch = state["epoch"]
    while epoch < total:
        r = round_of(epoch)
        while have_rounds < r:  # this round's relabelled episodes join the training windows
            if not (out / f"round{have_rounds}.msgpack").is_file():  # the policy that races this round:
                save_checkpoint(out, cfg.model, jax.device_get(params),  # a selection candidate
                                dict(sidecar_base, summary=dict(dagger_round=have_rounds, epoch=epoch)),
                                name=f"round{have_rounds}")
            have_rounds += 1
            eps = dagger_episodes(out, have_rounds, pred, jax.device_get(params), ccfg, cfg, manifest["seed"])
            w_tr = concat_windows(w_tr, make_windows(eps, cfg.window, cfg.stride))
        if r > 0 and epoch == cfg.epochs + (r - 1) * cfg.dagger_epochs:
            state["bad_epochs"] = 0  # a round's patience counts from its own first epoch
        if state["bad_epochs"] >= cfg.patience:
            if r >= rounds:
                break
            epoch = state["epoch"] = cfg.epochs + r * cfg.dagger_epochs  # early stop of this phase: next round
            state["bad_epochs"] = 0
            continue
        t0 = time.perf_counter()
        if cfg.oversample > 1 and (extra is None or len(extra) != len(w_tr)):  # once, and after DAgger grows w_tr
            extra = interacting(w_tr, track, n_cars)
        order = epoch_order(len(w_tr), np.random.default_rng([cfg.seed, epoch]), extra, cfg.oversample)
        Z = np.asarray(unroll(params)) if carry else None
        n_b = max(1, len(order) // B)
        losses = []
        bar = tqdm(range(n_b), desc=f"{cfg.model} epoch {epoch + 1}/{total}", unit="batch",
                   disable=not progress, leave=False)
        for i in bar:
            idx = order[i * B:(i + 1) * B]
            b = put(w_tr.take(idx), Z)
            if warm is not None:
                b = b._replace(u_warm=jax.device_put(warm[idx], shard), warm=jax.device_put(has_warm[idx], shard))
            params, opt_state, loss, U = train_step(params, opt_state, track_d, b)
            if warm is not None:
                warm[idx], has_warm[idx] = np.asarray(U), True
            losses.append(float(loss))
            bar.set_postfix(loss=f"{losses[-1]:.4g}")
        bar.close()
        val = evaluate(params, w_va)
        rec = dict(epoch=epoch + 1, train=float(np.mean(losses)), val=val, seconds=time.perf_counter() - t0,
                   dagger_round=r, train_windows=len(w_tr),
                   interaction_windows=None if extra is None else int(extra.sum()))
        state["history"].append(rec)
        if np.isfinite(val) and val < state["best_val"]:
            state.update(best_val=val, best_epoch=epoch + 1, bad_epochs=0)
            best = jax.device_get(params)
            save_checkpoint(out, cfg.model, best,
                            dict(sidecar_base, summary=dict(best_val=val, best_epoch=epoch + 1)))
        else:
            state["bad_epochs"] += 1
        state["epoch"] = epoch = epoch + 1
        blob = serialization.to_bytes({"params": jax.device_get(params), "opt_state": jax.device_get(opt_state),
                                       "best": best})
        _atomic_write(out / "state.msgpack", blob)
        _atomic_write(out / "state.json", json.dumps(dict(config=cfg_json, data=str(Path(data_dir).resolve()),
                                                          sha256=_sha256(blob), state=state), indent=1).encode())
        (out / "history.json").write_text(json.dumps(state["history"], indent=1))
        plot_curves(state["history"], out / "curves.png")
        if progress:
            print(f"{cfg.model} epoch {rec['epoch']}: train {rec['train']:.4g} val {val:.4g} "
                  f"({rec['seconds']:.1f} s)", file=sys.stderr)
    if state["best_epoch"] < 0:
        raise RuntimeError("training produced no finite validation loss; no checkpoint written")
    summary = dict(best_val=state["best_val"], best_epoch=state["best_epoch"], epochs_run=state["epoch"],
                   history=state["history"], wall_s=time.perf_counter() - t_start)
    side = json.loads((out / "model.json").read_text())
    side.pop("sha256"), side.pop("format"), side.pop("version"), side.pop("model"), side.pop("params_file")
    side["summary"] = dict(best_val=state["best_val"], best_epoch=state["best_epoch"], epochs_run=state["epoch"])
    ck = load_checkpoint(out)
    chosen = ck.params
    if cfg.select_races > 0:  # closed-loop selection (select.py), the untrained prior a candidate
        cands = {"prior": prior_params(jax.device_get(params)), "best_loss": ck.params}
        for k in range(rounds):  # e2e_bc: the policy at the end of each DAgger phase before the last
            if (out / f"round{k}.msgpack").is_file():
                cands[f"round{k}"] = load_checkpoint(out / f"round{k}.msgpack", cfg.model).params
        cands["last"] = jax.device_get(params)
        t0 = time.perf_counter()
        table = closed_loop_table(ck.predictor(), cands, track, cost, cfg.select_races, cfg.select_duration,
                                  game=race_game(ccfg)._replace(dt=plan_dt), role=cfg.select_role)
        pick = select(table)
        chosen = cands[pick]
        side["selection"] = dict(chosen=pick, role=cfg.select_role, seed=VAL_SEED, races=cfg.select_races,
                                 duration_s=cfg.select_duration, candidates=selection_summary(table), seconds=time.perf_counter() - t0)
        summary["selection"] = side["selection"]
        if progress:
            print(f"{cfg.model}: selected {pick!r} on {cfg.select_races} closed-loop races: " + ", ".join(
                f"{n} {describe(m)}" for n, m in table.items()), file=sys.stderr)
    save_checkpoint(out, cfg.model, chosen, side)
    return summary


def _hidden(text: str) -> tuple:
    """'256x5' or '64,64,32' -> tuple of ints."""
    if "x" in text:
        w, n = text.split("x")
        return (int(w),) * int(n)
    return tuple(int(h) for h in text.split(","))


def build_parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    ap = argparse.ArgumentParser(prog="nnod-train", description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True, choices=("neural_nod", "mlp_ig", "e2e_bc"))
    ap.add_argument("--data", required=True, help="nnod-collect dataset folder")
    ap.add_argument("--out", required=True, help="output folder (checkpoint, sidecar, curves)")
    ap.add_argument("--epochs", type=int, default=d.epochs)
    ap.add_argument("--batch", type=int, default=d.batch)
    ap.add_argument("--lr", type=float, default=d.lr)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--resume", action="store_true", help="continue from --out/state.msgpack")
    ap.add_argument("--hidden", type=_hidden, default=d.hidden, help="hidden layers: 256x5 or 64,64")
    ap.add_argument("--window", type=int, default=d.window, help="observed steps per window")
    ap.add_argument("--horizon", type=int, default=d.horizon,
                    help="inverse-game horizon (steps, >= window; 0 = window): the game is played over "
                         "the planners' horizon and compared with the window's observed steps")
    ap.add_argument("--stride", type=int, default=d.stride)
    ap.add_argument("--clip", type=float, default=d.clip, help="global gradient-norm clip")
    ap.add_argument("--val-frac", type=float, default=d.val_frac)
    ap.add_argument("--patience", type=int, default=d.patience)
    ap.add_argument("--max-iter", type=int, default=d.max_iter, help="forward ILQ iterations per solve")
    ap.add_argument("--restarts", type=int, default=d.restarts, help="forward solves per window (restarts)")
    ap.add_argument("--warm-start", action=argparse.BooleanOptionalAction, default=d.warm_start,
                    help="start each window's forward solve from its equilibrium of the previous epoch")
    ap.add_argument("--devices", type=int, default=0,
                    help="data-parallel devices (0 = all; on a CPU one host device per core, see the docstring)")
    ap.add_argument("--carry", type=int, default=d.carry,
                    help="neural_nod: ticks of carried opinions backpropagated into each window")
    ap.add_argument("--weight-decay", type=float, default=d.weight_decay, help="AdamW weight decay")
    ap.add_argument("--dagger-rounds", type=int, default=d.dagger_rounds,
                    help="e2e_bc: DAgger rounds (the expert relabels the states the policy visits)")
    ap.add_argument("--dagger-races", type=int, default=d.dagger_races, help="races per DAgger round")
    ap.add_argument("--dagger-epochs", type=int, default=d.dagger_epochs, help="epochs per DAgger round")
    ap.add_argument("--select-races", type=int, default=d.select_races,
                    help="closed-loop validation races of checkpoint selection (learning/select.py; 0: by loss)")
    ap.add_argument("--select-duration", type=float, default=d.select_duration,
                    help="length of each closed-loop validation race (s)")
    ap.add_argument("--select-role", choices=("ego", "rival"), default=d.select_role,
                    help="the car the candidates drive in selection: ego, or rival (the bc_rival setting's clone)")
    ap.add_argument("--oversample", type=int, default=d.oversample,
                    help="windows with the ego 0-20 m behind a rival appear this often per epoch (1 = off)")
    ap.add_argument("--modes", type=int, default=d.modes,
                    help="e2e_bc: control modes of a mixture head (the most probable mode drives; 1 = one mean)")
    ap.add_argument("--feedforward", action=argparse.BooleanOptionalAction, default=d.feedforward,
                    help="e2e_bc: the network gives the steering relative to the racing line's feed-forward")
    ap.add_argument("--plan-dt", type=float, default=d.plan_dt, metavar="S",
                    help="seconds per plan step of the inverse game and of selection, a whole number of control "
                         "periods (default 0: the dataset's, nnod-collect --plan-dt)")
    ap.add_argument("--weight-loss", type=float, default=d.weight_loss, metavar="W",
                    help="neural_nod / mlp_ig: add W x the error (--weight-target) of the ego's 4 slots at each window's "
                         "first tick against the recorded /ego/cost_weights (the expert's option; 0 = off)")
    ap.add_argument("--weight-target", choices=("weights", "options", "margin"), default=d.weight_target,
                    help="the error of --weight-loss: the weights' squared error (weights), or, neural_nod only, "
                         "the logistic loss of each ego opinion as the log-odds that its option is on (options), or "
                         "the hinge max(0, 2.98 - y z) whose minimiser is the committed branch (margin)")
    ap.add_argument("--nod-prior", choices=("game", "neutral"), default=d.nod_prior,
                    help="neural_nod: the untrained NOD: the fixed-weight game's opinions as an equilibrium (game), "
                         "or the ego's options undecided on the bifurcation at 3 lam* (neutral; networks.NOD_PRIORS)")
    ap.add_argument("--max-windows", type=int, default=0, help="cap the training windows (0 = all)")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    from race_sim.jax_setup import configure, split_host

    if a.devices != 1:  # before JAX starts
        split_host(host_devices(a.batch))
    configure(float64=True)
    cfg = TrainConfig(model=a.model, hidden=tuple(a.hidden), window=a.window, horizon=a.horizon,
                      stride=a.stride, batch=a.batch, epochs=a.epochs, lr=a.lr, clip=a.clip, seed=a.seed,
                      val_frac=a.val_frac, patience=a.patience, max_iter=a.max_iter, restarts=a.restarts, carry=a.carry,
                      weight_decay=a.weight_decay, select_races=a.select_races, select_duration=a.select_duration,
                      select_role=a.select_role, dagger_rounds=a.dagger_rounds, dagger_races=a.dagger_races,
                      dagger_epochs=a.dagger_epochs,
                      devices=a.devices, warm_start=a.warm_start, oversample=a.oversample, modes=a.modes,
                      feedforward=a.feedforward, plan_dt=a.plan_dt, weight_loss=a.weight_loss,
                      weight_target=a.weight_target, nod_prior=a.nod_prior)
    try:
        s = train(a.data, a.out, cfg, resume=a.resume, progress=not a.quiet, max_windows=a.max_windows or None)
    except (ValueError, RuntimeError) as exc:
        print(f"nnod-train: {exc}", file=sys.stderr)
        return 2
    print(f"nnod-train: {a.model} best val {s['best_val']:.4g} at epoch {s['best_epoch']} "
          f"({s['epochs_run']} epochs, {s['wall_s']:.0f} s) -> {a.out}/model.msgpack")
    return 0


if __name__ == "__main__":
    sys.exit(main())
