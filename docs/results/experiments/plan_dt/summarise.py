"""Paired summaries of the plan-step runs (2026-12-22; README.txt holds the commands).

  .venv/bin/python docs/results/experiments/plan_dt/summarise.py

Each pair is the same trials (same seed, track and start), the fixed-weight game ego: SR / OR,
collisions / off-tracks, and exact McNemar tests of the second run against the first.
"""
import json
import pathlib

from nnod_planner.evaluation.metrics import mcnemar

HERE = pathlib.Path(__file__).parent
ROOT = HERE.parents[1]  # docs/results
PAIRS = [  # (what, baseline file, variant file[, method]); the game ego unless a method is named
    ("id, default track, seed 0, 100 trials, 20 s: plan_dt 0.2", ROOT / "eval_id_100.json", "id_game_pdt0.2_seed0_100.json"),
    ("  ... plan_dt 0.2 + contact guard 1 s (the guard as shipped)", ROOT / "eval_id_100.json",
     "id_game_pdt0.2_guard_seed0_100.json"),
    ("  ... plan_dt 0.2 + the first guard (speed matching, no CONTACT_OPEN)", ROOT / "eval_id_100.json",
     "id_game_pdt0.2_gmatch_seed0_100.json"),
    ("  ... plan_dt 0.1 + the first guard", ROOT / "eval_id_100.json", "id_game_gmatch_seed0_100.json"),
    ("  Neural NOD (shipped checkpoint, trained at 0.1): plan_dt 0.2 + guard", ROOT / "eval_id_100.json",
     "id_learned_pdt0.2_guard_seed0_100.json", "neural_nod"),
    ("  MLP-IG (shipped checkpoint, trained at 0.1): plan_dt 0.2 + guard", ROOT / "eval_id_100.json",
     "id_learned_pdt0.2_guard_seed0_100.json", "mlp_ig"),
    ("settled, Thunderhill, seed 21, 20 trials, 60 s: plan_dt 0.2", HERE / "settled_th_game_base_seed21.json",
     "settled_th_game_plandt0.2_seed21.json"),
    ("  ... plan_dt 0.2 + contact guard 1 s", HERE / "settled_th_game_base_seed21.json",
     "settled_th_game_plandt0.2_guard_seed21.json"),
    ("settled, Spa, seed 0, 20 trials, 30 s: plan_dt 0.2", HERE / "settled_Spa_game_base_seed0.json",
     "settled_Spa_game_plandt0.2_seed0.json"),
    ("settled, Silverstone, seed 0, 20 trials, 30 s: plan_dt 0.2", HERE / "settled_Silverstone_game_base_seed0.json",
     "settled_Silverstone_game_plandt0.2_seed0.json"),
]
ENDURANCE = [("plan_dt 0.1 (RESULTS tables)", None), ("plan_dt 0.2", "nog"), ("plan_dt 0.2 + first guard", "gmatch"),
             ("plan_dt 0.2 + guard", "guard"), ("plan_dt 0.2 + guard with squeeze", "squeeze")]
TRAINED = HERE / "trained"  # stop 29: models trained at 0.2 s steps (trained/README.txt)
TRAINED_PAIRS = [  # (what, baseline file, variant file, method, baseline method)
    ("Neural NOD trained at 0.2 vs trained at 0.1, both raced at 0.2 + guard", HERE / "id_learned_pdt0.2_guard_seed0_100.json",
     TRAINED / "id_pdt_models_guard_seed0_100.json", "neural_nod", "neural_nod"),
    ("MLP-IG trained at 0.2 vs trained at 0.1, both raced at 0.2 + guard", HERE / "id_learned_pdt0.2_guard_seed0_100.json",
     TRAINED / "id_pdt_models_guard_seed0_100.json", "mlp_ig", "mlp_ig"),
    ("Neural NOD trained at 0.2 vs the table's (trained and raced at 0.1)", ROOT / "eval_id_100.json",
     TRAINED / "id_pdt_models_guard_seed0_100.json", "neural_nod", "neural_nod"),
    ("MLP-IG trained at 0.2 vs the table's (trained and raced at 0.1)", ROOT / "eval_id_100.json",
     TRAINED / "id_pdt_models_guard_seed0_100.json", "mlp_ig", "mlp_ig"),
    ("Neural NOD vs MLP-IG, both trained at 0.2 (seed 0)", TRAINED / "id_pdt_models_guard_seed0_100.json",
     TRAINED / "id_pdt_models_guard_seed0_100.json", "neural_nod", "mlp_ig"),
    ("Neural NOD trained at 0.2, seed 0: guard with squeeze vs guard", TRAINED / "id_pdt_models_guard_seed0_100.json",
     TRAINED / "id_seed0_squeeze.json", "neural_nod", "neural_nod"),
    ("MLP-IG trained at 0.2, seed 0: guard with squeeze vs guard", TRAINED / "id_pdt_models_guard_seed0_100.json",
     TRAINED / "id_seed0_squeeze.json", "mlp_ig", "mlp_ig"),
    ("the game, plan_dt 0.2: guard with squeeze vs guard", HERE / "id_game_pdt0.2_guard_seed0_100.json",
     TRAINED / "id_game_expert_squeeze_seed0_100.json", "game", "game"),
    ("Neural NOD trained at 0.2 vs the expert at 0.2", TRAINED / "id_game_expert_squeeze_seed0_100.json",
     TRAINED / "id_seed0_squeeze.json", "neural_nod", "expert"),
    ("Neural NOD trained at 0.2 vs the game, both with the squeeze guard", TRAINED / "id_game_expert_squeeze_seed0_100.json",
     TRAINED / "id_seed0_squeeze.json", "neural_nod", "game"),
]


def trials(path, method="game"):
    return json.loads(pathlib.Path(path).read_text())["methods"][method]["trials"]


def line(ts):
    n = len(ts)
    return (f"SR {sum(t['safe'] for t in ts) / n:4.0%} OR {sum(t['overtook'] for t in ts) / n:4.0%} "
            f"coll {sum(t['collided'] for t in ts)} off {sum(t['off_track'] for t in ts)}")


def main():
    for what, base, var, *method in PAIRS:
        var = HERE / var
        if not (pathlib.Path(base).is_file() and var.is_file()):
            print(f"{what}: missing {base if not pathlib.Path(base).is_file() else var}")
            continue
        paired(what, trials(base, *method), trials(var, *method))


def paired(what, a, b):
    """Print the paired SR / OR of trials a (before) and b (after) with exact McNemar tests."""
    sr = mcnemar([t["safe"] for t in a], [t["safe"] for t in b])
    orr = mcnemar([t["overtook"] for t in a], [t["overtook"] for t in b])
    print(f"{what}\n    before {line(a)}\n    after  {line(b)}\n    McNemar SR {sr['b10']} lost / {sr['b01']} won "
          f"p = {sr['p']:.3g}; OR {orr['b10']} lost / {orr['b01']} won p = {orr['p']:.3g}")


def trained():
    """Pairs of stop 29 (models trained at 0.2 s steps) and the spread over training seeds."""
    for what, base, var, method, base_method in TRAINED_PAIRS:
        if not (base.is_file() and var.is_file()):
            print(f"{what}: missing {base if not base.is_file() else var}")
            continue
        paired(what, trials(base, base_method), trials(var, method))
    print("training seeds 0, 1, 2 (trained at 0.2, raced at 0.2 + guard with squeeze; id seed 0, 100 trials):")
    for method in ("neural_nod", "mlp_ig"):
        cells = []
        for k in range(3):
            f = TRAINED / f"id_seed{k}{'_squeeze' if k == 0 else ''}.json"
            cells.append(f"seed {k}: {line(trials(f, method))}" if f.is_file() else f"seed {k}: missing")
        print(f"    {method}: " + "; ".join(cells))
    print("endurance, Thunderhill, plan_dt 0.2 + guard with squeeze: lap time / overtakes / crashes, block 30 | draws 0, 1, 2")
    for tag, method in (("pdt", "neural_nod"), ("pdt", "mlp_ig"), ("shipped", "neural_nod"), ("shipped", "mlp_ig")):
        cells = []
        for r in ("block30", "0", "1", "2"):
            f = TRAINED / "endurance" / f"{tag}_{method}_{r}.json"
            if not f.is_file():
                cells.append("missing")
                continue
            d = json.loads(f.read_text())
            cells.append(f"{d['lap_time_s'] if d['lap_time_s'] is not None else 'DNF'} s / {d['overtakes']} / {d['crashes']}")
        trained_at = "0.2" if tag == "pdt" else "0.1 (shipped)"
        print(f"    {method} trained at {trained_at:14s} " + " | ".join(cells))


def endurance():
    print("endurance, Thunderhill, the game ego: lap time / overtakes / crashes for the block-30 rival and draws 0, 1, 2")
    base = [ROOT / "endurance_thunderhill_game.json"] + [ROOT / "endurance_drawn" / f"endurance_thunderhill_game_draw{k}.json"
                                                       for k in range(3)]
    for what, tag in ENDURANCE:
        files = base if tag is None else [HERE / "endurance" / f"{tag}_game_{r}.json"
                                          for r in ("block30", "draw0", "draw1", "draw2")]
        if tag == "squeeze":
            files = [TRAINED / "endurance" / f"game_game_{r}.json" for r in ("block30", "0", "1", "2")]
        cells = []
        for f in files:
            if not f.is_file():
                cells.append("missing")
                continue
            d = json.loads(f.read_text())
            cells.append(f"{d['lap_time_s'] if d['lap_time_s'] is not None else 'DNF'} s / {d['overtakes']} / {d['crashes']}")
        print(f"    {what:30s} " + " | ".join(cells))


def laps():
    base = {r["track"]: r for r in json.loads((ROOT / "laps_game.json").read_text())["rows"] if r["speed_scale"] == 0.7}
    rows = json.loads((HERE / "laps_game_pdt0.2.json").read_text())["rows"]
    clean = sum(r["finished"] and not r["off_tracks"] and not r["stalls"] for r in rows)
    print(f"solo laps at speed scale 0.7, plan_dt 0.2: {clean} / {len(rows)} clean (finished, 0 off-tracks, 0 stalls); "
          "lap time / limit (plan_dt 0.1 in brackets):")
    print("    " + ", ".join(f"{r['track']} {r['ratio_to_limit']:.3f} ({base[r['track']]['ratio_to_limit']:.3f})" for r in rows))


if __name__ == "__main__":
    main()
    endurance()
    laps()
    trained()
