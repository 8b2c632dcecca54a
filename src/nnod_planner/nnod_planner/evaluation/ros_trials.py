"""nnod-eval --ros: the same trials raced through the ROS stack, one lockstep nnod-race each
(sim and planners as separate processes over DDS), for checking that both paths give the same
metrics.
"""
from __future__ import annotations

import json
import pathlib
import sys
import time

from ..defaults import SCENARIO_STALL_STOP
from .methods import BC_RIVAL_FOLDER, EvalContext, ego_weights, method_checkpoint

ROS_POLICY = {"game": "game", "neural_nod": "neural_nod", "mlp_ig": "mlp_ig", "e2e_bc": "e2e_bc",
              "neural_nod_unguarded": "neural_nod"}
OUTCOME_KEYS = {"safe": "safe", "overtook": "overtook", "leading_distance": "leading_distance_m",
                "collided": "collided", "off_track": "off_track", "overtakes": "overtakes"}


def ros_trial_params(method: str, ctx: EvalContext, q0, cost, horizon: int, float32: bool, bc_rival: bool,
                     theta_r=None, plan_dt: float | None = None, contact_guard: float | None = None,
                     stall_stop: int | None = None) -> dict:
    """The params YAML document of one --ros trial: the trial's start for the sim, the ego's
    weights / checkpoint and contact guard, the rival's drawn weights theta_r [N, K] (its game;
    its contact guard off, as headless) and every planner's cost (per-car speed scales and
    alat_dev weights), horizon and plan step, the ego's stall stop (None: the node's default;
    the rival's is the scenario's)."""
    import numpy as np

    common = {"horizon": int(horizon), "float32": bool(float32),
              "cost": {f: np.asarray(getattr(cost, f), float).reshape(-1).tolist() for f in ("v_scale", "alat_dev")}}
    if plan_dt is not None:
        common["plan_dt"] = float(plan_dt)
    ego = {"weights": ego_weights(ctx.n_cars).reshape(-1).tolist()}
    if contact_guard is not None:
        ego["contact_guard"] = float(contact_guard)
    if stall_stop is not None:
        ego["stall_stop"] = int(stall_stop)
    if method in ("neural_nod", "mlp_ig", "e2e_bc", "neural_nod_unguarded"):
        ego["checkpoint"] = str(method_checkpoint(ROS_POLICY[method], ctx))
    if method == "neural_nod_unguarded":
        ego["nod"] = {"break_indecision": False}
    doc = {"/**": {"ros__parameters": common},
           # a planner that is slow to answer (e.g. compiling under load) is waited for, not braked
           "/nnod_sim": {"ros__parameters": {"initial_state": np.asarray(q0, float).reshape(-1).tolist(),
                                             "lockstep_timeout": 120.0}},
           "/ego_planner": {"ros__parameters": ego}}
    rival = {"contact_guard": 0.0, "stall_stop": SCENARIO_STALL_STOP}  # the scenario's, as headless
    if bc_rival:
        rival["checkpoint"] = str(method_checkpoint(BC_RIVAL_FOLDER, ctx._replace(subdir="")))
    elif theta_r is not None:
        rival["weights"] = np.asarray(theta_r, float).reshape(-1).tolist()
    doc["/rival_planner"] = {"ros__parameters": rival}
    return doc


def ros_evaluate(method: str, ctx: EvalContext, q0s, blocks, cost, args, bc_rival: bool, thetas=None, progress: bool = True,
                 done: dict | None = None, on_batch=None, log=None):
    """Race every trial as a lockstep nnod-race (sim, two planners, separate processes over DDS)
    -> (outcome dict of numpy arrays [n], timing dict), as `evaluate` (done / on_batch / log
    per trial: a batch of one)."""
    import os
    import subprocess
    import tempfile

    import numpy as np
    import yaml
    from tqdm import tqdm

    exe = pathlib.Path(sys.executable).parent / "nnod-race"
    done = done or {}
    chunks = {i: {f: np.asarray(v) for f, v in done[i].items()} for i in range(len(q0s)) if i in done}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nnod-eval-ros-") as work:
        for i in tqdm([i for i in range(len(q0s)) if i not in done], desc=f"{method} (ros)",
                      disable=not progress, unit="race"):
            doc = ros_trial_params(method, ctx, q0s[i], cost, args.horizon, args.float32, bc_rival,
                                   None if thetas is None else thetas[i], getattr(args, "plan_dt", None),
                                   getattr(args, "contact_guard", None), getattr(args, "stall_stop", None))
            pfile = os.path.join(work, f"trial{i}.yaml")
            with open(pfile, "w") as f:
                yaml.safe_dump(doc, f)
            cmd = [str(exe), "--ego", ROS_POLICY[method], "--rival", "e2e_bc" if bc_rival else "game",
                   "--rival-block-weight", repr(float(blocks[i])), "--track", args.track, "--duration",
                   repr(args.duration), "--lockstep", "--params", pfile, "--work-dir", os.path.join(work, f"t{i}"),
                   "--timeout", "600", "--no-stagger", "--log-dir", os.path.join(work, f"t{i}", "logs")]
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode != 0 or not line:
                raise RuntimeError(f"trial {i}: nnod-race exited {out.returncode}:\n{(out.stdout + out.stderr)[-3000:]}")
            row = json.loads(line[-1][7:])
            if row.get("stale_events") or any((row.get("rejected_controls") or {}).values()):
                logs = "".join(p.read_text()[-1500:] for p in pathlib.Path(work, f"t{i}", "logs").glob("*.log"))
                print(f"nnod-eval: warning: trial {i} had stale or rejected controls "
                      f"({row.get('stale_events')} stale, {row.get('rejected_controls')}):\n{logs}", file=sys.stderr)
            chunk = {k: np.asarray([row[src]]) for k, src in OUTCOME_KEYS.items()}
            chunk["leading_distance"] = chunk["leading_distance"].astype(float)
            chunk["ego_mean_speed"] = np.full(1, np.nan)  # not in the race summary
            chunk["ego_fallbacks"] = np.zeros(1, int)
            chunks[i] = chunk
            if on_batch is not None:
                on_batch(i, chunk)
            if log is not None:
                log(f"{method} (ros): trial {i + 1}/{len(q0s)} done ({time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    res = {f: np.concatenate([chunks[i][f] for i in range(len(q0s))]) for f in chunks[0]}
    raced = len(q0s) - len(done)
    return res, {"compile_s": 0.0, "run_s": run_s, "resumed_trials": len(done),
                 "races_per_s": raced / run_s if run_s > 0 else float("inf")}
