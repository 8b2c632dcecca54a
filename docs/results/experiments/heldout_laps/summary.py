"""Summary of the held-out solo laps (RULE.txt): per method and speed scale, laps finished,
off-tracks, stalls, fallbacks and the lap time against the limit lap time.

  python docs/results/experiments/heldout_laps/summary.py
"""
import json
import pathlib
from collections import defaultdict

HERE = pathlib.Path(__file__).parent


def main():
    for f in ("laps_game.json", "laps_learned.json"):
        rows = json.loads((HERE / f).read_text())["rows"]
        groups = defaultdict(list)
        for r in rows:
            groups[(r["method"], r["speed_scale"])].append(r)
        for (m, v), g in groups.items():
            done = [r for r in g if r["finished"]]
            ratio = [r["ratio_to_limit"] for r in done]
            print(f"{m:10s} scale {v}: {len(done)} / {len(g)} finished, off-tracks {sum(r['off_tracks'] for r in g)}, "
                  f"stalls {sum(r['stalls'] for r in g)}, fallbacks {sum(r['fallbacks'] for r in g)}, "
                  f"collisions {sum(r['collisions'] for r in g)}, lap / limit {min(ratio):.3f}-{max(ratio):.3f}")


if __name__ == "__main__":
    main()
