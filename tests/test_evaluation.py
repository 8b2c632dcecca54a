"""Evaluation harness: metric definitions, a tiny batched evaluation end to end, the
indecision study."""
import json

import numpy as np
import pytest

from nnod_planner.defaults import CONTACT_GUARD, PLAN_DT, SCENARIO_STALL_STOP, STALL_STOP
from nnod_planner.evaluation import metrics
from nnod_planner.evaluation.eval import main
from nnod_planner.evaluation.methods import METHODS, EvalContext, MethodUnavailable, bc_rival
from nnod_planner.evaluation.trials import draw_trials


def outcomes(safe, overtook, lead, **kw):
    return dict(safe=np.array(safe), overtook=np.array(overtook), leading_distance=np.array(lead, float), **kw)


def test_rates_and_aeld_from_hand_made_outcomes():
    o = outcomes([True, True, False, True], [True, False, False, True], [12.0, -3.0, -20.0, 5.0],
                 collided=np.array([False, False, True, False]), off_track=np.array([False, False, True, False]))
    m = metrics.race_metrics(o)
    assert (m["n_trials"], m["n_safe"], m["n_overtake"]) == (4, 3, 2)
    assert m["SR"] == 0.75 and m["OR"] == 0.5
    assert m["AELD_mean"] == pytest.approx(-1.5)  # ego behind on average: negative
    assert m["AELD_std"] == pytest.approx(np.std([12.0, -3.0, -20.0, 5.0], ddof=1))
    assert m["n_collided"] == 1 and m["n_off_track"] == 1  # counted apart, same race
    lo, hi = m["AELD_ci95"]
    assert lo <= m["AELD_mean"] <= hi


def test_aeld_sign_follows_who_leads():
    ahead = metrics.race_metrics(outcomes([True] * 3, [True] * 3, [5.0, 8.0, 1.0]))
    behind = metrics.race_metrics(outcomes([True] * 3, [False] * 3, [-5.0, -8.0, -1.0]))
    assert ahead["AELD_mean"] > 0 > behind["AELD_mean"]


def test_unsafe_race_cannot_be_an_overtake():
    with pytest.raises(ValueError):
        metrics.race_metrics(outcomes([False], [True], [3.0]))


def test_wilson_interval_known_value():
    lo, hi = metrics.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert metrics.wilson_interval(0, 20)[0] == 0.0 and metrics.wilson_interval(20, 20)[1] == 1.0


def test_bootstrap_is_deterministic_per_seed():
    x = np.random.default_rng(3).normal(10.0, 5.0, 50)
    a, b = metrics.bootstrap_mean_interval(x, seed=1), metrics.bootstrap_mean_interval(x, seed=1)
    assert a == b
    assert a != metrics.bootstrap_mean_interval(x, seed=2)
    assert a[0] < x.mean() < a[1]


def test_trials_are_seeded_and_independent_of_their_number():
    from race_sim.track import load_track

    track = load_track("default")
    q4, th4, b4 = draw_trials(7, 4, track, "id")
    q2, th2, b2 = draw_trials(7, 2, track, "id")
    np.testing.assert_array_equal(np.asarray(q4[:2]), np.asarray(q2))
    np.testing.assert_array_equal(np.asarray(b4[:2]), np.asarray(b2))
    assert np.all((np.asarray(b4) >= 0) & (np.asarray(b4) <= 30))
    _, _, b_ood = draw_trials(7, 4, track, "ood")
    assert np.all((np.asarray(b_ood) >= 60) & (np.asarray(b_ood) <= 80))
    np.testing.assert_array_equal(np.asarray(th4[:, 1, 0]), np.asarray(b4))  # rival's block slot
    # --rival-lane 0,0: the same starts and block weights, a rival without a lane preference
    q0, th0, b0 = draw_trials(7, 4, track, "id", lane_range=(0.0, 0.0))
    np.testing.assert_array_equal(np.asarray(q0), np.asarray(q4))
    np.testing.assert_array_equal(np.asarray(b0), np.asarray(b4))
    assert np.all(np.asarray(th0[:, 1, 1:3]) == 0) and np.any(np.asarray(th4[:, 1, 1:3]) > 0)



def test_settled_starts_put_the_ego_at_the_following_gap_behind_the_same_rival():
    """--start settled: the rival keeps its drawn arc length, both cars sit on the racing line,
    heading along the track, at the rival's target speed, the ego 10 m behind; weights unchanged."""
    from race_sim import track as trk
    from race_sim.track import load_track

    track = load_track("default")
    q, th, b = draw_trials(7, 4, track, "id")
    qs, ths, bs = draw_trials(7, 4, track, "id", start="settled", rival_v_scale=0.5)
    np.testing.assert_array_equal(np.asarray(ths), np.asarray(th))
    np.testing.assert_array_equal(np.asarray(bs), np.asarray(b))
    for k in range(4):
        s_drawn, _ = trk.frenet(track, q[k, 1, :2])
        s, e = trk.frenet(track, qs[k, :, :2])
        tp = trk.lookup(track, s)
        assert abs(float(trk.wrap_ds(track, s[1] - s_drawn))) < 0.05
        assert abs(float(trk.wrap_ds(track, s[1] - s[0])) - 10.0) < 0.1
        np.testing.assert_allclose(np.asarray(e), np.asarray(tp.e_race), atol=0.05)
        v_r = 0.5 * float(trk.lookup(track, s[1]).v_ref)
        np.testing.assert_allclose(np.asarray(qs[k, :, 3]), [v_r, v_r], rtol=1e-3)
    assert not np.allclose(np.asarray(qs[:, :, 3]), np.asarray(q[:, :, 3]))
    with pytest.raises(ValueError, match="start must be one of"):
        draw_trials(7, 1, track, "id", start="parked")
    with pytest.raises(ValueError, match="N = 2"):
        draw_trials(7, 1, track, "id", n_cars=3, start="settled")


def test_learned_methods_load_checkpoints(tmp_path):
    """The shipped checkpoints build every learned method; a missing folder or a corrupt file
    is a MethodUnavailable that names it."""
    import shutil

    from nnod_planner.learning.learned_policy import MODELS_DIR
    from nnod_planner.racing_game import RacingGame

    game = RacingGame()
    for kind in ("neural_nod", "mlp_ig", "e2e_bc", "option_search"):
        pol = METHODS[kind](game, 0, EvalContext())
        assert callable(pol.init) and callable(pol.act)
    pol = bc_rival(game, EvalContext())  # the bc_rival setting's rival ships too
    assert callable(pol.init) and callable(pol.act)
    with pytest.raises(MethodUnavailable, match="needs a trained checkpoint.*nonexistent"):
        METHODS["mlp_ig"](game, 0, EvalContext(checkpoint_dir="/nonexistent"))
    shutil.copytree(MODELS_DIR / "mlp_ig", tmp_path / "mlp_ig")
    blob = tmp_path / "mlp_ig" / "model.msgpack"
    blob.write_bytes(blob.read_bytes()[:-10])
    with pytest.raises(MethodUnavailable, match="sha256"):
        METHODS["mlp_ig"](game, 0, EvalContext(checkpoint_dir=str(tmp_path)))
    with pytest.raises(MethodUnavailable, match="option_search.*MLP-IG.*sha256"):  # its rival model
        METHODS["option_search"](game, 0, EvalContext(checkpoint_dir=str(tmp_path)))
    assert main(["--setting", "noisy_data", "--methods", "mlp_ig", "--trials", "2", "--checkpoint-dir", str(tmp_path)]) == 2
    assert main(["--setting", "bc_rival", "--methods", "mlp_ig", "--trials", "2", "--checkpoint-dir", str(tmp_path)]) == 2
    assert main(["--methods", "nope"]) == 2
    for bad in ("-1", "nan", "1,2,3", "x"):
        assert main(["--methods", "game", "--alat-dev", bad]) == 2, bad
    for bad in ("1", "1,0", "-1,1", "0,nan", "a,b"):
        assert main(["--methods", "game", f"--rival-lane={bad}"]) == 2, bad
    for bad in (["--ego-circles", "1"], ["--ego-circles", "7"], ["--ego-circles", "3", "--ros"],
                ["--plan-dt", "0.05"], ["--plan-dt", "nan"], ["--plan-dt", "2"],
                ["--contact-guard", "-1"], ["--contact-guard", "nan"],
                ["--stall-stop", "-1"], ["--stall-stop", "101"]):
        assert main(["--methods", "game", *bad]) == 2, bad


def test_ros_trials_give_the_ego_the_guard_and_the_rival_none():
    """nnod-eval --ros: the ego node gets --contact-guard, the rival's stays off (as headless);
    the ego gets the stall stop, the rival the scenario's."""
    import jax.numpy as jnp

    from nnod_planner.costs import CostParams
    from nnod_planner.evaluation.ros_trials import ros_trial_params

    cost = CostParams(v_scale=jnp.array([0.7, 0.55]), alat_dev=jnp.zeros(2))
    q0 = jnp.zeros((2, 4))
    doc = ros_trial_params("game", EvalContext(), q0, cost, 21, False, False, jnp.zeros((2, 4)), 0.2, 1.0, 0)
    assert doc["/ego_planner"]["ros__parameters"]["contact_guard"] == 1.0
    assert doc["/ego_planner"]["ros__parameters"]["stall_stop"] == 0 and "stall_stop" not in doc["/**"]["ros__parameters"]
    assert doc["/rival_planner"]["ros__parameters"]["stall_stop"] == SCENARIO_STALL_STOP == 0  # the data's scenario
    assert doc["/rival_planner"]["ros__parameters"]["contact_guard"] == 0.0
    assert doc["/**"]["ros__parameters"]["plan_dt"] == 0.2


def test_four_race_evaluation_end_to_end(tmp_path, capsys):
    out = tmp_path / "eval.json"
    rc = main(["--setting", "id", "--methods", "game", "--trials", "4", "--batch", "4", "--duration", "3",
               "--horizon", "11", "--seed", "1", "--no-progress", "--json", str(out)])
    assert rc == 0
    assert "SR %" in capsys.readouterr().out
    rep = json.loads(out.read_text())
    g = rep["methods"]["game"]
    m, trials = g["metrics"], g["trials"]
    assert rep["config"]["steps"] == 30 and len(trials) == 4 == m["n_trials"]
    assert (rep["config"]["plan_dt"], rep["config"]["contact_guard"], rep["config"]["stall_stop"]) == (
        PLAN_DT, CONTACT_GUARD, STALL_STOP)  # the defaults
    assert m["n_safe"] == sum(t["safe"] for t in trials)
    assert m["n_overtake"] == sum(t["overtook"] for t in trials) <= m["n_safe"]
    assert m["n_collided"] == sum(t["collided"] for t in trials)
    assert m["AELD_mean"] == pytest.approx(np.mean([t["leading_distance"] for t in trials]))
    for t in trials:
        assert t["safe"] == (not t["collided"] and not t["off_track"])
        assert not t["overtook"] or (t["safe"] and t["leading_distance"] > 0)
        assert 0.0 <= t["block_weight"] <= 30.0
        assert np.isfinite(t["leading_distance"]) and t["ego_mean_speed"] > 0


def test_longer_plan_steps_race_the_same_control_ticks(tmp_path):
    """--plan-dt 0.2: the games plan in 0.2 s steps, the race still ticks every 0.1 s for its
    whole duration, and the config says both (a config without it reads as before)."""
    out = tmp_path / "eval.json"
    rc = main(["--methods", "game", "--trials", "2", "--batch", "2", "--duration", "3", "--horizon", "11",
               "--seed", "1", "--plan-dt", "0.2", "--no-progress", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["config"]["plan_dt"] == 0.2 and rep["config"]["dt"] == 0.1 and rep["config"]["steps"] == 30
    for t in rep["methods"]["game"]["trials"]:
        assert np.isfinite(t["leading_distance"]) and t["ego_mean_speed"] > 0


def test_indecision_guard_breaks_the_neutral_opinion():
    from nnod_planner.evaluation.indecision import run_study, summary

    r = run_study(lam=0.5, eps=1e-3, duration=20.0)
    s = summary(r)
    assert s["lam"] < s["lam_star"] < s["lam_guarded"]
    assert not s["neutral_unstable_unguarded"] and s["growth_rate_unguarded"] < 0
    assert s["neutral_unstable_guarded"] and s["growth_rate_guarded"] > 0
    assert s["max_abs_z_end_unguarded"] < 1e-2 * s["max_abs_z0"]  # stays indecisive
    assert s["min_abs_z_end_guarded"] > 0.5  # every opinion committed away from 0
    assert s["commit_time_s"] is not None


def test_report_rewrites_only_the_tables(tmp_path):
    """nnod-report fills the marked tables from result JSON and leaves the commentary alone."""
    from nnod_planner.evaluation import report

    res = tmp_path / "results"
    res.mkdir()
    met = {"SR": 0.9, "SR_ci95": [0.8, 0.95], "OR": 0.5, "OR_ci95": [0.4, 0.6], "AELD_mean": 3.25,
           "AELD_std": 1.5, "n_collided": 7, "n_off_track": 3}
    cfg = {"trials": 100, "seed": 0, "duration": 20.0, "track": "default", "plan_dt": 0.2, "contact_guard": 1.0}
    (res / "eval_id_100.json").write_text(json.dumps({"config": cfg, "methods": {"mlp_ig": {"metrics": met}}}))
    (res / "eval_ood_100.json").write_text(json.dumps({"config": {"trials": 100}, "methods": {}}))
    doc = tmp_path / "R.md"
    (res / "endurance_drawn").mkdir()
    for k, (lap, ov) in enumerate([(180.04, 3), (None, 1)]):
        (res / "endurance_drawn" / f"endurance_thunderhill_game_draw{k}.json").write_text(json.dumps(
            {"rivals": {"draw_seed": k}, "finished": lap is not None, "lap_time_s": lap, "overtakes": ov, "crashes": k}))
    blocks = "".join(f"<!-- table:{n} -->\nold\n<!-- /table:{n} -->\n"
                     for n in (*report.PAPER, "endurance", "endurance_drawn"))
    doc.write_text("# keep me\n" + blocks + "commentary stays\n")
    assert report.main(["--results", str(res), "--doc", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith("# keep me") and "commentary stays" in text and "\nold\n" not in text
    assert "| MLP-IG | 95 % | 93.7 % | 42.9 | 90 % [80, 95] | 50 % [40, 60] | 3.2 +- 1.5 | 7 / 3 |" in text
    assert "| Neural NOD | 95 % | 96.8 % | 50.9 | not run |" in text
    # a run from before --stall-stop had none
    assert "track default, plan steps of 0.2 s, the ego's contact guard 1 s, the ego planners' stall stop 0 (the rival's and the expert's 0);" in text
    assert "eval_bc_rival_100.json missing" in text
    assert text.count("plan steps of") == 1  # a run from before --plan-dt says nothing about it
    cfg.update(stall_stop=2, scenario_stall_stop=3)  # both rules are read from the run
    (res / "eval_id_100.json").write_text(json.dumps({"config": cfg, "methods": {"mlp_ig": {"metrics": met}}}))
    doc.write_text("# keep me\n" + blocks)
    assert report.main(["--results", str(res), "--doc", str(doc)]) == 0
    assert "the ego planners' stall stop 2 (the rival's and the expert's 3);" in doc.read_text()
    assert "| fixed-weight game (ours only) | 0, 1 | 180.0 s, DNF | 3, 1 (mean 2.0) | 0, 1 | 1 / 2 |" in text
    assert "| MLP-IG | not run |" in text
    doc.write_text("no markers")
    assert report.main(["--results", str(res), "--doc", str(doc)]) == 2


def test_report_seed_table_means_over_the_training_seeds(tmp_path):
    """The seed table lists every seed's row and the mean and range over them; a method with a
    single seed gets no row, and fewer than two seeds say so."""
    from nnod_planner.evaluation import report

    res = tmp_path / "results"
    (res / "seeds").mkdir(parents=True)
    met = lambda sr, o, a: {"SR": sr, "OR": o, "AELD_mean": a}  # noqa: E731
    assert "not run" in report.seed_table(res)
    (res / "eval_id_100.json").write_text(json.dumps({"config": {"trials": 100}, "methods": {
        "neural_nod": {"metrics": met(0.9, 0.5, 30.0)}, "game": {"metrics": met(1.0, 0.2, 10.0)}}}))
    (res / "seeds" / "eval_id_100_seed2.json").write_text(json.dumps({"config": {"trials": 100}, "methods": {
        "neural_nod": {"metrics": met(0.8, 0.7, 40.0)}}}))
    (res / "eval_id_100.json").write_text(json.dumps({"config": {"trials": 100}, "methods": {
        "neural_nod": {"metrics": met(0.9, 0.5, 30.0)}, "game": {"metrics": met(1.0, 0.2, 10.0)},
        "e2e_bc": {"metrics": met(0.3, 0.1, 5.0)}}}))
    # a seed's E2E-BC raced apart (its own file) joins that seed's rows
    (res / "seeds" / "eval_id_100_seed2_e2e_bc.json").write_text(json.dumps({"config": {"trials": 100}, "methods": {
        "e2e_bc": {"metrics": met(0.5, 0.3, 7.0)}}}))
    text = report.seed_table(res)
    assert "| **E2E-BC, mean (range) of 2 seeds** | | 40 % (30 % to 50 %) | 20 % (10 % to 30 %) | 6.0 (5.0 to 7.0) | |" in text
    assert "| Neural NOD | 0 | 90 % | 50 % | 30.0 | - |" in text and "| Neural NOD | 2 | 80 % | 70 % | 40.0 | - |" in text
    assert "| **Neural NOD, mean (range) of 2 seeds** | | 85 % (80 % to 90 %) | 60 % (50 % to 70 %) | 35.0 (30.0 to 40.0) | |" in text
    assert "fixed-weight game" not in text


def test_report_settled_table_has_a_row_per_track_and_method(tmp_path):
    """The settled table reads every settled/eval_settled_<track>.json: one row per track and
    method with its intervals and the paired p-values against Neural NOD (none for itself)."""
    from nnod_planner.evaluation import report

    res = tmp_path / "results"
    assert "not run" in report.settled_table(res)
    (res / "settled").mkdir(parents=True)
    met = {"SR": 1.0, "SR_ci95": [0.9, 1.0], "OR": 0.25, "OR_ci95": [0.1, 0.4], "AELD_mean": 12.5,
           "AELD_std": 2.0, "n_collided": 1, "n_off_track": 0}
    for t in ("default", "thunderhill"):
        (res / "settled" / f"eval_settled_{t}.json").write_text(json.dumps({
            "config": {"trials": 50, "seed": 0, "duration": 30.0, "track": t},
            "methods": {"neural_nod": {"metrics": met}, "game": {"metrics": met}},
            "mcnemar_vs_neural_nod": {"game": {"SR": {"p": 1.0}, "OR": {"p": 0.03125}}}}))
    text = report.settled_table(res)
    assert "50 paired trials per track" in text and "races of 30.0 s" in text
    for t in ("default", "thunderhill"):
        assert f"| {t}, ego stall stop 0 | Neural NOD | 100 % [90, 100] | 25 % [10, 40] | 12.5 +- 2.0 | 1 / 0 | - |" in text
        game_row = f"| {t}, ego stall stop 0 | fixed-weight game (ours only) | 100 % [90, 100] | 25 % [10, 40] | 12.5 +- 2.0 | 1 / 0 |"
        assert game_row + " 1 / 0.031 |" in text


def test_report_heldout_table_names_each_runs_track_seed_and_trials(tmp_path):
    """The held-out table reads every heldout/eval_*.json: one row per run and method, the run
    named by its track, trial seed, trials and race length."""
    from nnod_planner.evaluation import report

    res = tmp_path / "results"
    assert "not run" in report.heldout_table(res)
    (res / "heldout").mkdir(parents=True)
    met = {"SR": 0.5, "SR_ci95": [0.2, 0.8], "OR": 0.25, "OR_ci95": [0.1, 0.4], "AELD_mean": -3.0,
           "AELD_std": 1.5, "n_collided": 2, "n_off_track": 3}
    for name, track, seed, n in (("a", "default", 1, 100), ("b", "random:101", 0, 50)):
        (res / "heldout" / f"eval_{name}.json").write_text(json.dumps({
            "config": {"trials": n, "seed": seed, "duration": 20.0, "track": track, **({"stall_stop": 1} if seed else {})},
            "methods": {"mlp_ig": {"metrics": met}, "neural_nod": {"metrics": met}},
            "mcnemar_vs_neural_nod": {"mlp_ig": {"SR": {"p": 0.5}, "OR": {"p": 0.25}}}}))
    text = report.heldout_table(res)
    # and the ego's stall stop (a run from before the option: 0)
    for first in ("default, seed 1, 100 x 20.0 s, ego stall stop 1", "random:101, seed 0, 50 x 20.0 s, ego stall stop 0"):
        nn = f"| {first} | Neural NOD | 50 % [20, 80] | 25 % [10, 40] | -3.0 +- 1.5 | 2 / 3 | - |"
        assert nn in text, text
        assert f"| {first} | MLP-IG | 50 % [20, 80] | 25 % [10, 40] | -3.0 +- 1.5 | 2 / 3 | 0.5 / 0.25 |" in text
        assert text.index(nn) < text.index(f"| {first} | MLP-IG |")  # ORDER, not the file's order


def test_report_lap_table_shows_the_recoveries_a_clean_lap_can_hide(tmp_path):
    """A lap that the stall creep rescued is still clean (no off-track, no stall), so the lap table
    counts the creep and reverse recoveries per named track and summed over the random circuits."""
    from nnod_planner.evaluation import report

    res = tmp_path / "results"
    res.mkdir()
    assert "not run" in report.lap_table(res)
    row = lambda track, creep, rev: {"track": track, "method": "game", "speed_scale": 0.7, "finished": True,  # noqa: E731
                                     "lap_time_s": 100.0, "limit_lap_time_s": 101.0, "ratio_to_limit": 0.99,
                                     "progress_m": 2000.0, "min_speed_mps": 0.9, "off_tracks": 0, "stalls": 0,
                                     "fallbacks": 0, "stall_recoveries": creep, "reverse_recoveries": rev}
    (res / "laps_game.json").write_text(json.dumps({"rows": [row("Spa", 24, 1), row("random:0", 2, 0),
                                                             row("random:1", 3, 1)]}))
    text = report.lap_table(res)
    assert "| Spa | game | 0.7 | 100.0 s | 101.0 s | 0.990 | 0 | 0 | 0 | 24 / 1 | 0.9 |" in text
    assert "| 2 random circuits: 2 clean laps | game | 0.7 | | | 0.990-0.990 | 0 | 0 | 0 | 5 / 1 | 0.9 |" in text


def test_endurance_drawn_rivals_take_the_next_draw_at_each_respawn():
    """--rival-draw: the rival counts its own respawns (a jump along the track) and plays draw k
    after the k-th, started afresh; an ordinary tick keeps its draw and its memory."""
    import jax.numpy as jnp

    from race_sim.race import init_race, respawn
    from race_sim.runner import Policy, grid_start
    from race_sim.track import load_track

    from nnod_planner.evaluation.endurance import drawn_rivals

    track = load_track("default")
    # a stand-in rival whose memory is (its weights, ticks since it started)
    inner = Policy(lambda th, q0, tr: (th, 0), lambda th, m, s, tr: (jnp.zeros(2), (th, m[1] + 1), None))
    pol, draws = drawn_rivals(inner, track, seed=3, n=3)
    assert len(set(np.asarray(draws["block"]).round(6))) == 3 and np.all((0 <= draws["block"]) & (draws["block"] <= 30))
    q0 = grid_start(track, 100.0, jnp.array([0.0, 30.0]), jnp.zeros(2), jnp.full(2, 15.0))
    state = init_race(track, q0)
    mem = pol.act(None, pol.init(None, q0, track), state, track)[1]
    assert int(mem[1]) == 0 and float(mem[0][0][1, 0]) == pytest.approx(float(draws["block"][0]))
    mem = pol.act(None, mem, state._replace(progress=state.progress + 3.0), track)[1]  # driven 3 m: the same rival
    assert int(mem[1]) == 0 and int(mem[0][1]) == 2
    for k in (1, 2, 2):  # respawned 40 m ahead each time; past the last draw it keeps the last
        state = respawn(track, state, 1, state.position[1] + 40.0, 15.0)
        mem = pol.act(None, mem, state, track)[1]
        assert int(mem[1]) == k and int(mem[0][1]) == 1, k
        assert float(mem[0][0][1, 0]) == pytest.approx(float(draws["block"][k]))


def _run_doc(overtook, lead, seed=0):
    """A two-method nnod-eval document with hand-made per-trial outcomes."""
    trials = [{"trial": i, "safe": True, "overtook": bool(o), "leading_distance": float(d)}
              for i, (o, d) in enumerate(zip(overtook, lead))]
    cfg = {"setting": "id", "seed": seed, "trials": len(trials), "track": "default", "duration": 20.0}
    return {"config": cfg, "methods": {"game": {"trials": trials}, "expert": {"trials": trials}}}


def test_compare_pairs_two_runs_trial_by_trial(tmp_path, capsys):
    from nnod_planner.evaluation import compare

    a = _run_doc([1, 1, 1, 0, 0, 0, 0, 0], [5, 5, 5, -5, -5, -5, -5, -5])
    b = _run_doc([0, 1, 1, 1, 1, 1, 1, 1], [-5, 5, 5, 5, 5, 5, 5, 5])
    r = compare.compare_pair(a, "game", b, "game")
    # B passes in trials 3-7 where A does not (5), A in trial 0 where B does not (1):
    # p = 2 (C(6,0) + C(6,1)) / 2^6
    assert (r["OR"]["won"], r["OR"]["lost"]) == (5, 1) and r["OR"]["p"] == pytest.approx(14 / 64)
    assert (r["SR"]["won"], r["SR"]["lost"], r["SR"]["p"]) == (0, 0, 1.0)
    assert r["leading_distance_diff"]["mean"] == pytest.approx((5 * 10 - 10) / 8)
    pa, pb, pc = (tmp_path / f"{n}.json" for n in "abc")
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    pc.write_text(json.dumps(_run_doc([1] * 8, [1] * 8, seed=1)))
    assert compare.main([str(pa), str(pb)]) == 0
    out = capsys.readouterr().out
    assert "game" in out and "expert" in out and "won 5 / lost 1" in out
    assert compare.main([str(pa), str(pc)]) == 2  # other trials drawn: refused
    assert "seed 0 vs 1" in capsys.readouterr().err
    b["config"]["start"] = "random"  # a run from before --start drew random starts: still paired
    compare.check_paired(a, b)
    b["config"]["start"] = "settled"
    with pytest.raises(compare.CompareError, match="start 'random' vs 'settled'"):
        compare.check_paired(a, b)
    assert compare.main([str(pa), str(pb), "--pair", "game:mlp_ig"]) == 2
    assert "no method 'mlp_ig'" in capsys.readouterr().err
