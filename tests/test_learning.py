"""Learning pipeline: the inverse game recovers a known game's rival block weight; masked
entries are never read; checkpoints round-trip and fail clearly; a two-device sharded training
step (Neural NOD) equals the single-device one; nnod-collect writes rosbag2-readable bags and resumes;
nnod-train runs, writes its files and resumes.

Everything is tiny (horizon 4-6, networks of 8 units, races of 0.5 s) so that the whole file
runs in about a minute and a half on two shared cores; one compiled loss function serves the
recovery and the mask tests, and the two-device run starts in a background process when this
module is set up."""
import json
import os
import shutil
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from nnod_msgs_py.bag import BagReader
from nnod_planner.costs import default_weights
from nnod_planner.learning import data as D
from nnod_planner.learning import inverse_game as ig
from nnod_planner.learning import train as TR
from nnod_planner.learning.networks import make_predictor
from race_sim.runner import grid_start
from race_sim.track import load_track

T = 6  # inverse-game horizon of the recovery and mask tests
TRUE_BLOCK = 12.0
COST = D.cost_params(D.CollectConfig())
SIGMA = ig.Sigma()

TWO_DEVICE = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np, optax
    jax.config.update("jax_enable_x64", True)
    from race_sim.track import load_track
    from race_sim.runner import random_start
    from race_sim.vehicle import step as joint_step
    from nnod_planner.learning import data as D, inverse_game as ig, train as TR
    from nnod_planner.learning.networks import make_predictor
    assert len(jax.devices()) == 2, jax.devices()
    track = load_track("default")
    T, B = 4, 4
    pred = make_predictor("neural_nod", 2, (8, 8))
    game = ig.game_for("neural_nod", 2, T)
    cost = D.cost_params(D.CollectConfig())
    rng = np.random.default_rng(0)
    xs, us = [], []
    for k in range(B):  # centre-line drives with noise as observations
        q = random_start(jax.random.PRNGKey(k), track, 2)
        U = np.asarray(game.initial_controls(track, q)) + rng.normal(size=(T, 2, 2)) * [0.5, 0.01]
        Q = [q]
        for t in range(T):
            Q.append(joint_step(Q[-1], jnp.asarray(U[t]), 0.1))
        xs.append(np.stack(Q).reshape(T + 1, 8))
        us.append(U)
    mx = rng.random((B, T + 1, 8)) > 0.2
    mx[:, 0] = True
    mu = rng.random((B, T, 2, 2)) > 0.2
    batch = ig.Window(jnp.asarray(np.stack(xs)), jnp.asarray(mx), jnp.asarray(np.stack(us)), jnp.asarray(mu))
    params0 = pred.init(jax.random.PRNGKey(0))
    res = {"init": [np.asarray(a).tolist() for a in jax.tree_util.tree_leaves(params0)]}
    for n in (1, 2):
        mesh = TR.make_mesh(n)
        tx = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(1e-2))
        step, _ = TR.make_steps(pred, game, cost, ig.Sigma(), tx, mesh)
        shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
        repl = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        b = jax.device_put(batch, shard)
        assert len(b.x.sharding.device_set) == n and b.x.addressable_shards[0].data.shape[0] == B // n
        p = jax.device_put(jax.tree_util.tree_map(jnp.array, params0), repl)
        p, o, loss, _ = step(p, tx.init(p), jax.device_put(track, repl), b)
        leaf = jax.tree_util.tree_leaves(p)[0]
        assert len(leaf.sharding.device_set) == n and leaf.sharding.is_fully_replicated
        res[n] = dict(loss=float(loss), params=[np.asarray(a).tolist() for a in jax.tree_util.tree_leaves(p)],
                      mu=[np.asarray(a).tolist() for a in jax.tree_util.tree_leaves(o[1][0].mu)])
    # Fresh (unplaced) parameters, as pred.init returns them: the second step must reuse the
    # first one's executables (it once compiled the whole inverse game again).
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda ev, d, **kw: compiles.append(ev) if ev == "/jax/core/compile/backend_compile_duration" else None)
    p = jax.tree_util.tree_map(jnp.array, params0)
    p, o, _, _ = step(p, tx.init(p), track, batch)
    n_first = len(compiles)
    step(p, o, track, batch)
    res["compiles"] = [n_first, len(compiles) - n_first]
    # With the weight term (recorded weights on every window): the per-device sums, reduced after
    # the shard_map, give the one-device step too.
    wb = batch._replace(theta=jnp.asarray(rng.uniform(0.0, 3.0, (B, 2, 4))))
    res["weight_loss"] = {}
    for n in (1, 2):
        mesh = TR.make_mesh(n)
        tx = optax.sgd(1e-2)
        step, _ = TR.make_steps(pred, game, cost, ig.Sigma(), tx, mesh, weight_loss=1.0)
        repl = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        b = jax.device_put(wb, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data")))
        p = jax.device_put(jax.tree_util.tree_map(jnp.array, params0), repl)
        p, _, loss, _ = step(p, tx.init(p), jax.device_put(track, repl), b)
        res["weight_loss"][n] = dict(loss=float(loss), params=[np.asarray(a).tolist() for a in jax.tree_util.tree_leaves(p)])
    json.dump(res, open(sys.argv[1], "w"))
""")


@pytest.fixture(scope="module", autouse=True)
def two_device_run(tmp_path_factory):
    """The two-device comparison runs in its own interpreter (XLA_FLAGS must precede the jax
    import), in the background while the other tests of this module run."""
    out = tmp_path_factory.mktemp("two_device") / "result.json"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_ENABLE_X64="1")
    proc = subprocess.Popen([sys.executable, "-c", TWO_DEVICE, str(out)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.fixture(scope="module")
def track():
    return load_track("default")


@pytest.fixture(scope="module")
def block_problem(track):
    """A known game (rival block weight 12, all else default) observed without noise: the
    equilibrium from four starts with the ego 9 m behind on the other side of the track. The
    one compiled function f(params, window) -> ((loss, aux), grad) serves these tests."""
    model = ig.ConstantWeights(default_weights(2, 0.0), ((1, 0),))
    game = ig.game_for("mlp_ig", 2, T)
    f = jax.jit(jax.value_and_grad(lambda p, w: ig.batch_loss(model, game, COST, SIGMA, p, track, w, True),
                                   has_aux=True))
    starts = [(100.0, 1.5), (900.0, -1.5), (1700.0, 1.0), (2500.0, -1.0)]
    q0 = jnp.stack([grid_start(track, s, jnp.array([0.0, 9.0]), jnp.array([o, -o]), jnp.array([16.0, 13.0]))
                    for s, o in starts])
    B = q0.shape[0]
    x = jnp.zeros((B, T + 1, 8)).at[:, 0].set(q0.reshape(B, 8))
    mx = jnp.zeros((B, T + 1, 8), bool).at[:, 0].set(True)
    w0 = ig.Window(x, mx, jnp.zeros((B, T, 2, 2)), jnp.zeros((B, T, 2, 2), bool))  # only x_0: a cold solve
    (_, (_, _, Qp, Up)), _ = f(model.init(TRUE_BLOCK), w0)
    obs = ig.Window(Qp.reshape(B, T + 1, 8), jnp.ones((B, T + 1, 8), bool), Up, jnp.ones((B, T, 2, 2), bool))
    assert np.isfinite(np.asarray(Qp)).all()
    return model, game, f, obs


def test_inverse_game_recovers_the_rival_block_weight(block_problem):
    model, _, f, obs = block_problem
    p = model.init(24.0)
    tx = optax.adam(optax.exponential_decay(1.0, 25, 0.5))
    st = tx.init(p)
    (loss0, _), g = f(p, obs)
    for k in range(150):  # stops once both criteria below hold (each step costs a solve)
        up, st = tx.update(g, st, p)
        p = optax.apply_updates(p, up)
        (loss1, _), g = f(p, obs)
        if abs(float(p["theta"][0]) - TRUE_BLOCK) < 0.1 and float(loss1) < float(loss0) / 100:
            break
    block = float(p["theta"][0])
    print(f"recovered block weight {block:.4f} (true {TRUE_BLOCK}) in {k + 1} steps; loss {float(loss0):.3g} -> {float(loss1):.3g}")
    assert abs(block - TRUE_BLOCK) < 0.5, f"recovered block weight {block}, true {TRUE_BLOCK}"
    assert float(loss1) < float(loss0) / 10, (float(loss0), float(loss1))


def test_masked_entries_contribute_nothing(block_problem, track):
    model, game, f, obs = block_problem
    rng = np.random.default_rng(0)
    mx = rng.random(obs.mask_x.shape) > 0.3
    mx[:, 1] = True  # every entry observed at least once (x_0 is interpolated from the rest)
    mu = rng.random(obs.mask_u.shape) > 0.3
    w1 = obs._replace(mask_x=jnp.asarray(mx), mask_u=jnp.asarray(mu))
    junk_x = np.where(mx, np.asarray(obs.x), np.nan)
    junk_x[:, :, 0] = np.where(mx[:, :, 0], junk_x[:, :, 0], 1e4)
    junk_u = np.where(mu, np.asarray(obs.u), 37.0)
    w2 = w1._replace(x=jnp.asarray(junk_x), u=jnp.asarray(junk_u))
    p = model.init(20.0)
    (l1, a1), g1 = f(p, w1)
    (l2, a2), g2 = f(p, w2)
    assert np.isfinite(float(l1)) and float(l1) > 0
    np.testing.assert_array_equal(np.asarray(l1), np.asarray(l2))
    np.testing.assert_array_equal(np.asarray(g1["theta"]), np.asarray(g2["theta"]))
    assert int(a1[1]) == int(mx[:, 1:].sum() + mu.sum())
    # An observed entry does count.
    w3 = w1._replace(x=w1.x.at[0, 1, 0].add(1.0))  # t = 1 is observed everywhere
    assert float(f(p, w3)[0][0]) != float(l1)
    # A window with nothing observed is an error, in the loss and when cutting windows.
    empty = w1._replace(mask_x=w1.mask_x.at[2].set(False), mask_u=w1.mask_u.at[2].set(False))
    with pytest.raises(ValueError, match=r"window\(s\) \[2\] have no observed entry"):
        ig.batch_loss(model, game, COST, SIGMA, p, track, empty)
    x = np.zeros((11, 8))
    m = np.ones((11, 8), bool)
    m[2:9] = False
    u = np.zeros((10, 2, 2))
    mu_e = np.ones((10, 2, 2), bool)
    mu_e[2:8] = False
    ep = D.Episode("race", x, m, u, mu_e)
    with pytest.raises(ValueError, match="no observed entry"):
        D.make_windows([ep], 4, 2)


def test_weight_error_scores_the_ego_row_against_the_recorded_weights(track):
    """`inverse_game.weight_error` (nnod-train --weight-loss): the squared error of the 4 ego
    weights at each window's first tick against the recorded ones; windows without a recorded
    ego row count nothing; its gradient pulls the weights to the recorded ones."""
    base = default_weights(2)
    base[0, :4] = (2.0, 0.0, 0.0, 0.0)
    model = ig.ConstantWeights(base, ((0, 2),))  # the ego's inside weight free
    rec = np.full((3, 2, 4), np.nan)
    rec[0, 0], rec[1, 0] = (2.0, 0.0, 3.0, 0.0), (3.0, 0.0, 0.0, 3.0)
    rec[:2, 1] = base[1]  # the rival row does not enter
    rec[1, 1, 0] = 99.0
    B, T = 3, 4
    q0 = grid_start(track, 100.0, jnp.array([0.0, 10.0]), jnp.zeros(2), jnp.array([15.0, 14.0]))
    x = np.tile(np.asarray(q0).reshape(1, 1, 8), (B, T + 1, 1))
    w = ig.Window(jnp.asarray(x), jnp.ones((B, T + 1, 8), bool), jnp.zeros((B, T, 2, 2)),
                  jnp.zeros((B, T, 2, 2), bool), theta=jnp.asarray(rec))
    f = jax.jit(lambda p: ig.weight_error(model, None, p, track, w))
    v = 1.0
    sse, n = f(model.init(v))
    assert float(n) == 8.0  # two recorded windows, 4 ego slots each
    np.testing.assert_allclose(float(sse), (v - 3) ** 2 + (1 + v ** 2 + 9), rtol=1e-12)
    g = jax.jit(jax.grad(lambda p: f(p)[0]))(model.init(v))["theta"]
    np.testing.assert_allclose(np.asarray(g), [2 * (v - 3) + 2 * v], rtol=1e-12)
    sse0, n0 = jax.jit(lambda p: ig.weight_error(model, None, p, track, w._replace(theta=jnp.full((B, 2, 4), jnp.nan))))(
        model.init(v))
    assert float(sse0) == 0.0 and float(n0) == 0.0


def test_option_targets_score_each_ego_opinion_against_its_recorded_option(track):
    """`weight_error(..., target="options")` (nnod-train --weight-target options): per recorded
    window, sum_l log(1 + exp(-y_l z_l)) over the ego's 4 carried opinions, y_l = +1 where the
    recorded weight is on (> OPTION_ON) and -1 where off; its gradient pushes each opinion towards
    its option's sign; target "margin": the hinge max(0, m - y_l z_l), 0 on the committed branch;
    unrecorded windows count nothing; the neutral prior scores log 2 per slot; refused for a model
    without opinions."""
    from typing import NamedTuple

    from nnod_planner.learning.networks import prior_params

    net = make_predictor("neural_nod", 2, (8, 8), nod_prior="neutral")

    class FreeOpinions(NamedTuple):  # neural_nod whose carried opinions are free parameters
        inner: object
        kind: str = "neural_nod"
        n_cars: int = 2

        def z0(self, params, track, q):
            return params["z"]

        def eta(self, params, track, q):
            return self.inner.eta(params["net"], track, q)

    rec = np.full((3, 2, 4), np.nan)
    rec[0, 0], rec[1, 0] = (3.0, 0.0, 3.0, 0.0), (0.0, 2.0, 0.0, 0.0)  # inside, follow; window 2 unrecorded
    rec[:2, 1] = default_weights(2)[1]
    B, T = 3, 4
    q0 = grid_start(track, 100.0, jnp.array([0.0, 10.0]), jnp.zeros(2), jnp.array([15.0, 14.0]))
    x = np.tile(np.asarray(q0).reshape(1, 1, 8), (B, T + 1, 1))
    w = ig.Window(jnp.asarray(x), jnp.ones((B, T + 1, 8), bool), jnp.zeros((B, T, 2, 2)),
                  jnp.zeros((B, T, 2, 2), bool), theta=jnp.asarray(rec))
    p_net = prior_params(net.init(jax.random.PRNGKey(0), jnp.float64))
    z = jnp.zeros((2, 4)).at[0].set(jnp.array([1.0, -2.0, 0.5, 3.0]))
    model = FreeOpinions(net)
    f = jax.jit(lambda p: ig.weight_error(model, None, p, track, w, "options"))
    err, n = f(dict(z=z, net=p_net))
    assert float(n) == 8.0
    sp = lambda a: np.log1p(np.exp(a))
    zl = np.array([1.0, -2.0, 0.5, 3.0])
    want = sp(-zl * [1, -1, 1, -1]).sum() + sp(-zl * [-1, 1, -1, -1]).sum()  # y of inside, of follow
    np.testing.assert_allclose(float(err), want, rtol=1e-12)
    g = np.asarray(jax.jit(jax.grad(lambda p: f(p)[0]))(dict(z=z, net=p_net))["z"])
    sig = lambda a: 1 / (1 + np.exp(-a))
    y1, y2 = np.array([1, -1, 1, -1]), np.array([-1, 1, -1, -1])
    gw = -y1 * sig(-y1 * zl) - y2 * sig(-y2 * zl)  # d/dz log(1 + exp(-y z)) = -y sigmoid(-y z)
    np.testing.assert_allclose(g[0], gw, rtol=1e-12)
    np.testing.assert_allclose(g[1], 0.0)  # the rival's row does not enter
    # target "margin": the hinge max(0, m - y z), m the neutral prior's branch (z = 3 tanh z)
    m = ig.option_margin()
    np.testing.assert_allclose(m, 3.0 * np.tanh(m), rtol=1e-12)
    assert 2.9 < m < 3.0
    fm = jax.jit(lambda p: ig.weight_error(model, None, p, track, w, "margin"))
    err_m, n_m = fm(dict(z=z, net=p_net))
    hinge = lambda y: np.maximum(0.0, m - y * zl)
    np.testing.assert_allclose(float(err_m), hinge(y1).sum() + hinge(y2).sum(), rtol=1e-12)
    assert float(n_m) == 8.0
    gm = np.asarray(jax.jit(jax.grad(lambda p: fm(p)[0]))(dict(z=z, net=p_net))["z"])
    np.testing.assert_allclose(gm[0], -y1 * (hinge(y1) > 0) - y2 * (hinge(y2) > 0), rtol=1e-12)
    # committed on the recorded branch, the hinge is 0 (its minimiser is the decision)
    zb = jnp.zeros((2, 4)).at[0].set(jnp.asarray(m * y1))
    w1 = w._replace(theta=w.theta.at[1:].set(jnp.nan))  # only the inside window recorded
    assert float(jax.jit(lambda p: ig.weight_error(model, None, p, track, w1, "margin"))(dict(z=zb, net=p_net))[0]) == 0.0
    # the real network at the neutral prior: every ego option undecided, log 2 per slot
    err0, n0 = jax.jit(lambda p: ig.weight_error(net, ig.game_for("neural_nod", 2, T), p, track, w, "options"))(p_net)
    np.testing.assert_allclose(float(err0), 8 * np.log(2.0), rtol=1e-9)
    assert float(n0) == 8.0
    with pytest.raises(ValueError, match="weight_target.*only neural_nod"):
        ig.weight_error(ig.ConstantWeights(default_weights(2), ((0, 2),)), None, {"theta": jnp.ones(1)}, track, w,
                        "options")
    with pytest.raises(ValueError, match="weight_target"):
        ig.check_weight_target("neural_nod", "logits")


def test_windows_of_longer_plan_steps_sample_the_recorded_ticks():
    """every = 2 (0.2 s plan steps over 0.1 s ticks): a window of L steps holds the states of
    ticks k, k + 2, ..., k + 2 L and the controls of ticks k, k + 2, ...; starts every `stride`
    ticks; every = 1 is the plain cut."""
    S = 12
    x = np.arange(S + 1, dtype=float)[:, None] * np.ones((1, 8))
    u = np.arange(S, dtype=float)[:, None, None] * np.ones((1, 2, 2))
    ep = D.Episode("race", x, np.ones_like(x, bool), u, np.ones_like(u, bool))
    w = D.make_windows([ep], 3, 4, every=2)
    np.testing.assert_array_equal(w.start, [0, 4])  # a window spans 6 ticks: starts 0, 4 (8 + 6 > 12)
    np.testing.assert_array_equal(w.x[:, :, 0], [[0, 2, 4, 6], [4, 6, 8, 10]])
    np.testing.assert_array_equal(w.u[:, :, 0, 0], [[0, 2, 4], [4, 6, 8]])
    plain = D.make_windows([ep], 3, 4)
    np.testing.assert_array_equal(plain.x[:, :, 0], [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]])
    assert D.ticks_per_step(0.1) == 1 and D.ticks_per_step(0.2) == 2 and D.ticks_per_step(0.30000000000000004) == 3
    with pytest.raises(ValueError, match="whole number of control periods"):
        D.ticks_per_step(0.15)
    with pytest.raises(ValueError, match=">= 1"):
        D.make_windows([ep], 3, 4, every=0)
    cfg = D.CollectConfig(plan_dt=0.2)  # the dataset's plan step: in its JSON, and both players' game
    assert cfg.to_json()["plan_dt"] == 0.2 and D.CollectConfig.from_json(cfg.to_json()) == cfg
    assert "plan_dt" not in D.CollectConfig().to_json() and D.race_game(cfg).dt == 0.2
    # the solver rule: 0 for the shipped datasets (a manifest without it), stored when not 0
    assert "stall_stop" not in D.CollectConfig().to_json() and D.race_game(D.CollectConfig()).stall_stop == 0
    ss = D.CollectConfig(stall_stop=1)
    assert D.CollectConfig.from_json(ss.to_json()) == ss and D.race_game(ss).stall_stop == 1
    from nnod_planner.learning.inverse_game import game_for
    assert game_for("neural_nod", 2, 21).stall_stop == 0 == game_for("mlp_ig", 2, 21).stall_stop  # an equilibrium


def test_inverse_game_at_longer_plan_steps_fits_a_race_recorded_every_tick(track):
    """A game planned in 0.2 s steps and driven at 10 Hz (each plan control held for two ticks),
    recorded every 0.1 s: the windows that sample every second tick match the game's plan at
    its true block weight (loss ~ 0, up to the two half-steps' integration), a wrong weight
    does not, and the gradient points to the true one; comparing plan step j with tick j
    instead (every = 1) fits nothing."""
    from race_sim.vehicle import step as joint_step

    Tp = 4  # plan steps of 0.2 s
    model = ig.ConstantWeights(default_weights(2, 0.0), ((1, 0),))
    game = ig.game_for("mlp_ig", 2, Tp, dt=0.2)
    f = jax.jit(jax.value_and_grad(lambda p, w: ig.batch_loss(model, game, COST, SIGMA, p, track, w, True),
                                   has_aux=True))
    starts = [(100.0, 1.5), (900.0, -1.5), (1700.0, 1.0)]
    q0 = jnp.stack([grid_start(track, s, jnp.array([0.0, 9.0]), jnp.array([o, -o]), jnp.array([16.0, 13.0]))
                    for s, o in starts])
    B = q0.shape[0]
    x = jnp.zeros((B, Tp + 1, 8)).at[:, 0].set(q0.reshape(B, 8))
    mx = jnp.zeros((B, Tp + 1, 8), bool).at[:, 0].set(True)
    (_, (_, _, _, Up)), _ = f(model.init(TRUE_BLOCK), ig.Window(x, mx, jnp.zeros((B, Tp, 2, 2)), jnp.zeros((B, Tp, 2, 2), bool)))
    eps = []
    for b in range(B):  # the race at 10 Hz: plan control j applied at ticks 2 j and 2 j + 1
        U = np.repeat(np.asarray(Up[b]), 2, axis=0)  # [2 Tp, N, 2]
        Q = [q0[b]]
        for t in range(2 * Tp):
            Q.append(joint_step(Q[-1], jnp.asarray(U[t]), D.DT, clip_speed=False))
        xq = np.stack([np.asarray(q).reshape(8) for q in Q])
        eps.append(D.Episode(f"r{b}", xq, np.ones_like(xq, bool), U, np.ones_like(U, bool)))

    def window(every):
        w = D.make_windows(eps, Tp, 2 * Tp, every=every)
        return ig.Window(jnp.asarray(w.x), jnp.asarray(w.mask_x), jnp.asarray(w.u), jnp.asarray(w.mask_u))

    (l_true, _), _ = f(model.init(TRUE_BLOCK), window(2))
    (l_wrong, _), g = f(model.init(24.0), window(2))
    (l_ticks, _), _ = f(model.init(TRUE_BLOCK), window(1))
    print(f"loss at the true weight {float(l_true):.3g}, at 24 {float(l_wrong):.3g}; step j vs tick j {float(l_ticks):.3g}")
    assert float(l_true) < 0.02 and float(l_wrong) > 5 * float(l_true)
    assert float(g["theta"][0]) > 0, "the gradient at 24 points down, to the true 12"
    assert float(l_ticks) > 10 * float(l_true)


def test_interaction_windows_are_found_and_oversampled(track):
    """Windows whose first state has the ego 0-20 m behind the rival (observed) are flagged,
    and an epoch's order holds them `factor` times, every other window once."""
    from race_sim.track import to_xy

    S = 40  # ticks; windows of 4 steps every 4: starts 0, 4, ..., 36
    gap = np.where(np.arange(S + 1) < 20, -10.0, 30.0)  # ego 10 m behind, then 30 m ahead
    gap[8] = -25.0  # too far behind at the third window's start
    s_r = 500.0 + 5.0 * np.arange(S + 1)
    xy = np.asarray(to_xy(track, jnp.asarray(np.stack([s_r + gap, s_r], 1)), jnp.zeros((S + 1, 2))))
    x = np.zeros((S + 1, 2, 4))
    x[..., :2], x[..., 3] = xy, 20.0
    x = x.reshape(S + 1, 8)
    m = np.ones_like(x, bool)
    m[12, 4:6] = False  # the rival's position unobserved at the fourth window's start
    ep = D.Episode("race", x, m, np.zeros((S, 2, 2)), np.ones((S, 2, 2), bool))
    w = D.make_windows([ep], 4, 4)
    flag = D.interacting(w, track, 2)
    np.testing.assert_array_equal(w.start, 4 * np.arange(10))
    np.testing.assert_array_equal(flag, [True, True, False, False, True] + [False] * 5)
    order = D.epoch_order(len(w), np.random.default_rng(0), flag, 3)
    np.testing.assert_array_equal(np.bincount(order, minlength=len(w)), np.where(flag, 3, 1))
    plain = D.epoch_order(len(w), np.random.default_rng(0))
    np.testing.assert_array_equal(plain, np.random.default_rng(0).permutation(len(w)))  # factor 1: unchanged
    with pytest.raises(ValueError, match="oversample must be >= 1"):
        TR.train("nowhere", "nowhere", TR.TrainConfig(oversample=0))


def test_checkpoint_round_trip_and_clear_errors(tmp_path, track):
    pred = make_predictor("neural_nod", 2, (8, 8))
    params = pred.init(jax.random.PRNGKey(1))
    side = dict(n_cars=2, hidden=[8, 8], norm=dict(feature_mean=[0.0] * 12, feature_std=[1.0] * 12))
    TR.save_checkpoint(tmp_path / "a", "neural_nod", params, side)
    raw = (tmp_path / "a" / "model.msgpack").read_bytes()
    assert not raw.startswith(b"\x80"), "not a pickle"
    ck = TR.load_checkpoint(tmp_path / "a")
    assert ck.kind == "neural_nod"
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(ck.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    q0 = grid_start(track, 50.0, jnp.array([0.0, 10.0]), jnp.array([1.0, -1.0]), jnp.array([15.0, 14.0]))
    z0 = jax.jit(lambda p, q: ck.predictor().z0(p, track, q))
    np.testing.assert_allclose(np.asarray(z0(ck.params, q0)), np.asarray(z0(params, q0)))
    with pytest.raises(TR.CheckpointError, match="not mlp_ig"):
        TR.load_checkpoint(tmp_path / "a", kind="mlp_ig")
    # Corrupt: one flipped byte.
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    bad = bytearray(raw)
    bad[len(bad) // 2] ^= 0xFF
    (tmp_path / "b" / "model.msgpack").write_bytes(bytes(bad))
    with pytest.raises(TR.CheckpointError, match="sha256 does not match"):
        TR.load_checkpoint(tmp_path / "b")
    # Corrupt in a way the sha256 cannot see (sidecar rewritten to match): msgpack fails.
    junk = b"\xc1not msgpack at all"
    (tmp_path / "b" / "model.msgpack").write_bytes(junk)
    s = json.loads((tmp_path / "b" / "model.json").read_text())
    s["sha256"] = TR._sha256(junk)
    (tmp_path / "b" / "model.json").write_text(json.dumps(s))
    with pytest.raises(TR.CheckpointError, match="not a msgpack parameter file"):
        TR.load_checkpoint(tmp_path / "b")
    # Mismatched: the sidecar describes another network.
    shutil.copytree(tmp_path / "a", tmp_path / "c")
    s = json.loads((tmp_path / "c" / "model.json").read_text())
    s["hidden"] = [16, 16]
    (tmp_path / "c" / "model.json").write_text(json.dumps(s))
    with pytest.raises(TR.CheckpointError, match="shape"):
        TR.load_checkpoint(tmp_path / "c")
    s["hidden"], s["model"] = [8, 8], "mlp_ig"
    (tmp_path / "c" / "model.json").write_text(json.dumps(s))
    with pytest.raises(TR.CheckpointError, match="do not match the model"):
        TR.load_checkpoint(tmp_path / "c")
    (tmp_path / "c" / "model.json").unlink()
    with pytest.raises(TR.CheckpointError, match="missing"):
        TR.load_checkpoint(tmp_path / "c")
    # The NOD prior is part of the model: read back from the sidecar, a bad one refused.
    pn = make_predictor("neural_nod", 2, (8, 8), nod_prior="neutral")
    TR.save_checkpoint(tmp_path / "n", "neural_nod", params, dict(side, nod_prior="neutral"))
    ckn = TR.load_checkpoint(tmp_path / "n")
    assert ckn.predictor().module.prior == "neutral"
    zn = np.asarray(ckn.predictor().z0(ckn.params, track, q0))
    np.testing.assert_allclose(zn, np.asarray(pn.z0(params, track, q0)), atol=1e-6)
    assert np.abs(zn - np.asarray(z0(params, q0))).max() > 0.5  # another prior than the first checkpoint's
    s = json.loads((tmp_path / "n" / "model.json").read_text())
    s["nod_prior"] = "decided"
    (tmp_path / "n" / "model.json").write_text(json.dumps(s))
    with pytest.raises(TR.CheckpointError, match="bad model config.*nod_prior"):
        TR.load_checkpoint(tmp_path / "n")


def test_noisy_observation_model_becomes_masks(tmp_path):
    S = 30
    cfg = D.CollectConfig(duration=S * D.DT, noisy=True)
    k = np.arange(S + 1)
    q = np.zeros((S + 1, 2, 4))
    q[:, 0, 0] = 10.0 * k * D.DT
    q[:, 1, 0] = 10.0 * k * D.DT + 10
    race = dict(q=q, s=q[..., 0], e=np.zeros((S + 1, 2)), progress=q[..., 0], status=np.zeros((S + 1, 2), int),
                u=np.ones((S, 2, 2)) * [1.0, 0.01], theta=np.tile(default_weights(2), (S, 1, 1)),
                meta=dict(index=0))
    D.write_bag(tmp_path / "n.mcap", race, cfg, seed=5, index=0)
    ep = D.read_bag(tmp_path / "n.mcap", steps=S)
    assert ep.x.shape == (S + 1, 8) and ep.u.shape == (S, 2, 2)
    assert not ep.mask_x.all() and ep.mask_x.any() and not ep.mask_u.all()
    assert (ep.mask_x[:, :4].all(1) | ~ep.mask_x[:, :4].any(1)).all(), "a car is observed whole or not"
    assert (~ep.mask_x[:, 4:] & ep.mask_x[:, :4].all(1, keepdims=True)).any(), "rival occluded at times"
    err = np.where(ep.mask_x, ep.x - q.reshape(S + 1, 8), 0.0)
    assert 0 < np.abs(err).max() < 1.0, "observation noise, small"
    np.testing.assert_array_equal(ep.u[ep.mask_u], race["u"][ep.mask_u])
    # the recorded weights are read back on the ticks that were kept, NaN on the dropped ones
    rec = np.isfinite(ep.theta).all(axis=(1, 2))
    assert rec.any() and not rec.all() and (rec <= ep.mask_x[:-1].any(1)).all()
    np.testing.assert_array_equal(ep.theta[rec], race["theta"][rec])
    # a reverse-gear control (stall manoeuvre) is recorded as such and read back as missing
    race["reverse"] = np.zeros((S, 2), bool)
    race["reverse"][3:6, 0] = True
    D.write_bag(tmp_path / "r.mcap", race, D.CollectConfig(duration=S * D.DT), seed=5, index=0)
    ep = D.read_bag(tmp_path / "r.mcap", steps=S)
    assert not ep.mask_u[3:6, 0].any() and ep.mask_u[:3, 0].all() and ep.mask_u[6:, 0].all() and ep.mask_u[:, 1].all()


def test_settled_races_keep_their_rival_and_the_config_of_older_datasets():
    """--settled-every K: race i % K == 0 starts settled (its rival's weights as drawn), every
    other race is drawn exactly as without it; at 0 the config's JSON is what it was before."""
    from nnod_planner.learning.data.config import CollectConfig
    from nnod_planner.learning.data.races import race_draws

    plain, mixed = CollectConfig(), CollectConfig(settled_every=2)
    assert "settled_every" not in plain.to_json() and CollectConfig.from_json(plain.to_json()) == plain
    assert CollectConfig.from_json(mixed.to_json()) == mixed
    for i in (0, 1, 2, 3):
        a, b = race_draws(plain, 5, i), race_draws(mixed, 5, i)
        np.testing.assert_array_equal(a["theta_r"], b["theta_r"])
        assert b["start"] == ("settled" if i % 2 == 0 else "random") and a["start"] == "random"
        if i % 2:
            np.testing.assert_array_equal(a["q0"], b["q0"])
        else:
            assert b["q0"][0, 3] == b["q0"][1, 3] and not np.array_equal(a["q0"], b["q0"])


def test_collect_bags_readable_and_resumable_then_train(tmp_path, capsys, monkeypatch):
    from rosbags.highlevel import AnyReader

    out = tmp_path / "ds"
    args = ["--out", str(out), "--seed", "3", "--duration", "0.5", "--horizon", "4", "--settled-every", "2", "--quiet"]
    assert D.main(args + ["--races", "2"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["format"] == "nnod-dataset" and m["seed"] == 3 and m["config"]["horizon"] == 4
    assert sorted(m["races"]) == ["race_00000.mcap", "race_00001.mcap"]
    assert [r["start"] for r in m["races"].values()] == ["settled", "random"]  # race 0 % 2 == 0
    assert m["races"]["race_00000.mcap"]["start_gap_m"] == pytest.approx(10.0, abs=1e-6)
    want = {"/clock": ("rosgraph_msgs/msg/Clock", 6), "/race/state": ("sensor_msgs/msg/JointState", 6),
            "/ego/control": ("sensor_msgs/msg/JointState", 5), "/rival/control": ("sensor_msgs/msg/JointState", 5),
            "/ego/cost_weights": ("sensor_msgs/msg/JointState", 5)}
    for name, entry in m["races"].items():
        assert 0.0 <= entry["rival_block"] <= 30.0 and entry["finite"]
        path = out / name
        assert BagReader(path).topics() == want
        with AnyReader([path]) as reader:
            assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == want
            states = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                      if c.topic == "/race/state"]
        assert list(states[0].name[:4]) == ["ego/x", "ego/y", "ego/psi", "ego/v"]
        np.testing.assert_allclose(np.asarray(states[0].position).reshape(2, 8)[:, :4], np.asarray(entry["q0"]))
    _, eps = D.load_dataset(out)
    assert eps[0].x.shape == (6, 8) and eps[0].mask_x.all() and eps[0].mask_u.all()
    assert eps[0].theta.shape == (5, 2, 4) and np.isfinite(eps[0].theta).all()  # /ego/cost_weights
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    capsys.readouterr()
    assert D.main(args + ["--races", "2"]) == 0
    assert "2 skipped" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")} == stamps
    # One more race in a spawned worker (it finds the race compiled in the persistent cache).
    assert D.main(args + ["--races", "3", "--workers", "2"]) == 0
    assert "2 skipped" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap") if p.name in stamps} == stamps
    m3 = json.loads((out / "manifest.json").read_text())
    assert sorted(m3["races"]) == ["race_00000.mcap", "race_00001.mcap", "race_00002.mcap"]
    assert BagReader(out / "race_00002.mcap").topics() == want
    with pytest.raises(SystemExit):
        D.main(["--races", "2"])  # --out is required
    capsys.readouterr()
    assert D.main(args + ["--races", "3", "--plan-dt", "0.15"]) == 2  # not a whole number of ticks
    assert "whole number of control periods" in capsys.readouterr().err
    assert D.main(args + ["--races", "3", "--stall-stop", "-1"]) == 2
    assert "--stall-stop in [0, 100]" in capsys.readouterr().err

    # nnod-train end to end on it (e2e_bc: no game to compile), then resumed.
    models = tmp_path / "bc"
    targs = ["--model", "e2e_bc", "--data", str(out), "--out", str(models), "--window", "2", "--stride", "1",
             "--batch", "2", "--hidden", "8,8", "--select-races", "2", "--select-duration", "2", "--quiet"]
    # (closed-loop selection, a compiled race per call, is checked once: in the DAgger run below)
    for model, bad in (("mlp_ig", "0.15"), ("e2e_bc", "0.05")):  # refused before anything is compiled
        assert TR.main([*targs[:1], model, *targs[2:], "--plan-dt", bad]) == 2
        assert "plan_dt" in capsys.readouterr().err
    for bad in (["--weight-loss", "1"], ["--model", "mlp_ig", "--weight-loss", "nan"]):  # e2e_bc has no weights
        assert TR.main(targs + bad) == 2
        assert "weight_loss" in capsys.readouterr().err
    assert TR.main([*targs[:1], "mlp_ig", *targs[2:], "--nod-prior", "neutral"]) == 2  # only neural_nod has a NOD
    assert "nod_prior" in capsys.readouterr().err
    assert TR.main([*targs[:1], "mlp_ig", *targs[2:], "--weight-loss", "1", "--weight-target", "options"]) == 2
    assert "weight_target" in capsys.readouterr().err  # only neural_nod has opinions
    assert TR.main([*targs[:1], "neural_nod", *targs[2:], "--weight-target", "options"]) == 2
    assert "give weight_loss > 0" in capsys.readouterr().err  # the target of a term that is off
    assert TR.main(targs + ["--epochs", "2", "--select-races", "0"]) == 0
    for f in ("model.msgpack", "model.json", "state.msgpack", "state.json", "curves.png", "history.json"):
        assert (models / f).is_file(), f
    assert [h["epoch"] for h in json.loads((models / "history.json").read_text())] == [0, 1, 2]
    assert TR.main(targs + ["--epochs", "3", "--resume", "--select-races", "0"]) == 0
    hist = json.loads((models / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [0, 1, 2, 3]
    ck = TR.load_checkpoint(models, kind="e2e_bc")
    assert ck.config["train"]["train_races"] and ck.config["norm"]["windows"] > 0
    u = jax.jit(lambda p, q: ck.predictor().control(p, load_track("default"), q))(
        ck.params, jnp.asarray(eps[0].x[:1].reshape(1, 2, 4)))
    assert u.shape == (1, 2, 2) and np.all(np.abs(np.asarray(u)[..., 1]) <= 0.25)

    # DAgger rounds: the policy that raced each round is kept and is a selection candidate (the
    # expert's relabelling is replaced by the dataset's own episodes: no expert game to compile).
    from nnod_planner.learning import dagger
    raced = []
    monkeypatch.setattr(dagger, "dagger_episodes",
                        lambda out, r, pred, params, *a: raced.append((r, params)) or eps)
    dag = tmp_path / "dagger"
    assert TR.main([*targs[:5], str(dag), *targs[6:], "--epochs", "1", "--dagger-rounds", "2",
                    "--dagger-epochs", "1"]) == 0
    assert [r for r, _ in raced] == [1, 2]
    for k, (_, params) in enumerate(raced):  # round<k> holds the parameters that raced round k + 1
        kept = TR.load_checkpoint(dag / f"round{k}.msgpack", kind="e2e_bc").params
        jax.tree_util.tree_map(np.testing.assert_array_equal, kept, params)
    sel = json.loads((dag / "model.json").read_text())["selection"]["candidates"]
    assert set(sel) == {"prior", "best_loss", "round0", "round1", "last"}
    # Patience counts within a round: with a frozen model (lr 0) every epoch after the first is
    # "no better", yet each round still trains its epochs on its new data.
    assert TR.main([*targs[:5], str(tmp_path / "frozen"), *targs[6:], "--epochs", "1", "--dagger-rounds", "2",
                    "--dagger-epochs", "1", "--patience", "1", "--lr", "0"]) == 0
    hist = json.loads((tmp_path / "frozen" / "history.json").read_text())
    assert [h.get("dagger_round") for h in hist] == [None, 0, 1, 2]


def test_two_device_sharded_step_equals_single_device(two_device_run):
    proc, out = two_device_run
    log, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, log[-3000:]
    res = json.loads(out.read_text())
    one, two = res["1"], res["2"]
    assert np.isfinite(one["loss"]) and abs(one["loss"] - two["loss"]) <= 1e-9 * abs(one["loss"])
    for a, b in zip(one["mu"], two["mu"]):  # first Adam moment = 0.1 * the (clipped) gradient
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-5, atol=1e-9)
    moved = 0.0
    for a, b, a0 in zip(one["params"], two["params"], res["init"]):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-6, atol=1e-7)
        moved = max(moved, float(np.abs(np.asarray(a) - np.asarray(a0)).max()))
    assert moved > 1e-3, "the step changed the parameters"
    first, second = res["compiles"]
    assert first >= 1 and second == 0, res["compiles"]
    w1, w2 = res["weight_loss"]["1"], res["weight_loss"]["2"]
    assert w1["loss"] > one["loss"] + 1e-3, "the weight term is in the loss"
    assert abs(w1["loss"] - w2["loss"]) <= 1e-9 * abs(w1["loss"])
    for a, b in zip(w1["params"], w2["params"]):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-6, atol=1e-7)


def test_shipped_checkpoints_load_and_predict(track):
    import nnod_planner

    root = os.path.join(os.path.dirname(nnod_planner.__file__), "models")
    q = grid_start(track, 300.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([16.0, 14.0]))
    Q = jnp.broadcast_to(q, (4, 2, 4))
    for sub, kind in [(s, k) for s in ("", "noisy") for k in ("neural_nod", "mlp_ig", "e2e_bc")]:
        ck = TR.load_checkpoint(os.path.join(root, sub, kind), kind=kind)
        pred = ck.predictor()
        if kind == "neural_nod":
            z0, eta = jax.jit(lambda p: (pred.z0(p, track, q), pred.eta(p, track, Q)))(ck.params)
            assert z0.shape == (2, 4) and eta.d.shape == (4, 2, 4) and bool((eta.d > 0).all())
            out = [z0, *eta]
        elif kind == "mlp_ig":
            out = [jax.jit(lambda p: pred.theta(p, track, Q))(ck.params)]
            assert out[0].shape == (4, 2, 4)
        else:
            out = [jax.jit(lambda p: pred.control(p, track, Q))(ck.params)]
            assert out[0].shape == (4, 2, 2)
        assert all(np.isfinite(np.asarray(a)).all() for a in out), kind
        assert ck.game() is None or ck.game().horizon == ck.config["game"]["horizon"]


def test_a_checkpoint_planned_at_another_plan_step_warns():
    """The shipped checkpoints were trained at 0.2 s plan steps (defaults.PLAN_DT): loading one
    into a 0.1 s game warns, into its own step (or without a game) does not; E2E-BC plans nothing."""
    import warnings

    from nnod_planner.defaults import PLAN_DT
    from nnod_planner.learning.learned_policy import load_model

    assert PLAN_DT == 0.2
    with pytest.warns(UserWarning, match="trained with plan steps of 0.2 s and now plans with 0.1 s"):
        load_model("neural_nod", plan_dt=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_model("neural_nod", plan_dt=0.2)
        load_model("mlp_ig")
        load_model("e2e_bc", plan_dt=0.1)


def test_split_host_gives_one_device_per_core_before_jax_starts():
    """nnod-train's CPU data parallelism: split_host(n) before JAX starts gives n host devices;
    after jax is imported it leaves XLA_FLAGS alone (it would only leak into child processes)."""
    code = ("import os\nfrom race_sim.jax_setup import split_host\n{pre}split_host(2)\nimport jax\n"
            "print(len(jax.devices()), os.environ.get('XLA_FLAGS', ''))")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    for pre, want in (("", (2, "--xla_force_host_platform_device_count=2")), ("import jax\n", (1, ""))):
        out = subprocess.run([sys.executable, "-c", code.format(pre=pre)], env=env, capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        n, _, flags = out.stdout.strip().splitlines()[-1].partition(" ")
        assert (int(n), flags.partition(" --xla_cpu")[0]) == want, out.stdout


def test_split_host_lets_a_device_straggle_at_a_collective():
    """A host device that reaches a psum 5 s after the other (a loaded machine) is waited for;
    with split_host's straggle_s at 1 s XLA aborts the process: the flags are XLA's."""
    code = ("import time, numpy as np\nfrom race_sim.jax_setup import split_host\nsplit_host(2{wait})\n"
            "import jax, jax.numpy as jnp\n"
            "slow = lambda i: (time.sleep(5.0 * int(i)), np.float32(1.0))[1]\n"
            "f = jax.pmap(lambda i: jax.lax.psum(jax.pure_callback(slow, jax.ShapeDtypeStruct((), jnp.float32), i), 'i'),"
            " axis_name='i')\nprint(float(f(jnp.arange(2))[0]))")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    for wait, ok in (("", True), (", 1", False)):
        out = subprocess.run([sys.executable, "-c", code.format(wait=wait)], env=env, capture_output=True, text=True,
                             timeout=120)
        assert (out.returncode == 0) == ok, out.stderr[-2000:]
        if ok:
            assert out.stdout.strip().splitlines()[-1] == "2.0"
        else:
            assert "Termination timeout" in out.stderr
