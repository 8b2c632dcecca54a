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
             ("plan_dt 0.2 + guard", "guard")]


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
        a, b = trials(base, *method), trials(var, *method)
        sr = mcnemar([t["safe"] for t in a], [t["safe"] for t in b])
        orr = mcnemar([t["overtook"] for t in a], [t["overtook"] for t in b])
        print(f"{what}\n    before {line(a)}\n    after  {line(b)}\n    McNemar SR {sr['b10']} lost / {sr['b01']} won "
              f"p = {sr['p']:.3g}; OR {orr['b10']} lost / {orr['b01']} won p = {orr['p']:.3g}")


def endurance():
    print("endurance, Thunderhill, the game ego: lap time / overtakes / crashes for the block-30 rival and draws 0, 1, 2")
    base = [ROOT / "endurance_thunderhill_game.json"] + [ROOT / "endurance_drawn" / f"endurance_thunderhill_game_draw{k}.json"
                                                       for k in range(3)]
    for what, tag in ENDURANCE:
        files = base if tag is None else [HERE / "endurance" / f"{tag}_game_{r}.json"
                                          for r in ("block30", "draw0", "draw1", "draw2")]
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
