"""nnod-report: the result tables of docs/RESULTS.md from the evaluation JSON files.

Example: python -m nnod_planner.evaluation.report --results docs/results --doc docs/RESULTS.md

Reads docs/results/eval_<setting>_100.json (nnod-eval --json),
endurance_<track>_<method>.json (nnod-endurance --json), endurance_drawn/ (the same with
--rival-draw K: endurance_<track>_<method>_draw<K>.json) and laps_game.json, laps_learned.json
(the lap tables, `python -m nnod_planner.evaluation.lap_table`), seeds/eval_id_100_seed<k>.json
(the same trials with training seed k's checkpoints, `nnod-eval --checkpoint-dir`; seed 0 is
eval_id_100.json), settled/eval_settled_<track>.json (`nnod-eval --start settled`), heldout/eval_*.json (the id setting
on other trial seeds and tracks) and rewrites the blocks between
`<!-- table:<name> -->` and `<!-- /table:<name> -->` in the document; everything else (the
commentary) is left alone. A missing result file gives a row that says so.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys

# The paper's numbers (Tables 1-3 and the endurance race): (SR %, OR %, AELD m).
PAPER = {
    "id": {"mlp_ig": (95, 93.7, 42.9), "e2e_bc": (90, 88.9, 39.4), "neural_nod": (95, 96.8, 50.9)},
    "ood": {"mlp_ig": (82, 62.2, None), "e2e_bc": (66, 60.6, None), "neural_nod": (91, 76.9, None)},
    "bc_rival": {"mlp_ig": (70, 61.4, None), "e2e_bc": (55, 61.8, None), "neural_nod": (87, 74.7, None)},
    "noisy_data": {"mlp_ig": (78, 53.9, None), "e2e_bc": (62, 75.8, None), "neural_nod": (81, 82.7, None)},
}
PAPER_ENDURANCE = {"neural_nod": (101.4, 9, 0), "mlp_ig": (114.2, 7, 2), "e2e_bc": (110.1, 9, 3)}
NAMES = {"neural_nod": "Neural NOD", "mlp_ig": "MLP-IG", "e2e_bc": "E2E-BC", "game": "fixed-weight game (ours only)",
         "nod_prior": "untrained Neural NOD prior (ours only)", "expert": "expert, knows the rival (ours only)", "neural_nod_unguarded": "Neural NOD without the guard (ours only)"}
ORDER = ("neural_nod", "mlp_ig", "e2e_bc", "neural_nod_unguarded", "nod_prior", "game", "expert")


def _pct(x, ci=None) -> str:
    s = f"{100 * x:.0f} %"
    return s + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else "")


def eval_table(results: pathlib.Path, setting: str) -> str:
    path = results / f"eval_{setting}_100.json"
    head = ("| method | paper SR | paper OR | paper AELD (m) | ours SR [95 % CI] | ours OR [95 % CI] | "
            "ours AELD (m, mean +- std) | collisions / off-tracks | McNemar p vs Neural NOD (SR / OR) |"
            "\n|---|---|---|---|---|---|---|---|---|")
    if not path.is_file():
        return head + f"\n| (not run: {path} missing) | | | | | | | | |"
    doc = json.loads(path.read_text())
    methods, cfg = doc["methods"], doc.get("config", {})
    mc = doc.get("mcnemar_vs_neural_nod", {})
    rows = [f"Protocol: {cfg.get('trials', '?')} paired trials (every method the same starts and rivals), seed "
            f"{cfg.get('seed', '?')}, races of {cfg.get('duration', '?')} s, track {cfg.get('track', '?')}"
            + (f", plan steps of {cfg['plan_dt']:g} s, the ego's contact guard {cfg.get('contact_guard', 0):g} s, "
               f"the ego planners' stall stop {cfg.get('stall_stop', 0)} (the rival's and the expert's "
               f"{cfg.get('scenario_stall_stop', 0)})" if "plan_dt" in cfg else "")
            + "; Wilson 95 % intervals; exact McNemar tests on the paired outcomes.\n", head]
    for m in [m for m in ORDER if m in methods or m in PAPER[setting]]:
        p = PAPER[setting].get(m)
        ps = ("-", "-", "-") if p is None else (f"{p[0]} %", f"{p[1]} %", "-" if p[2] is None else f"{p[2]}")
        if m in methods:
            r = methods[m]["metrics"]
            ours = (_pct(r["SR"], r["SR_ci95"]), _pct(r["OR"], r["OR_ci95"]),
                    f"{r['AELD_mean']:.1f} +- {r['AELD_std']:.1f}", f"{r['n_collided']} / {r['n_off_track']}")
        else:
            ours = ("not run", "", "", "")
        t = mc.get(m)
        mcn = "-" if t is None else f"{t['SR']['p']:.2g} / {t['OR']['p']:.2g}"
        rows.append(f"| {NAMES.get(m, m)} | {' | '.join(ps)} | {' | '.join(ours)} | {mcn} |")
    return "\n".join(rows)


def endurance_table(results: pathlib.Path, track: str = "thunderhill") -> str:
    rows = ["| method | paper lap time | paper overtakes | paper crashes | ours lap time | ours overtakes | "
            "ours crashes | ours note |", "|---|---|---|---|---|---|---|---|"]
    for m in ("neural_nod", "mlp_ig", "e2e_bc", "game"):
        p = PAPER_ENDURANCE.get(m)
        ps = ("-", "-", "-") if p is None else (f"{p[0]} s", str(p[1]), str(p[2]))
        path = results / f"endurance_{track}_{m}.json"
        if not path.is_file():
            rows.append(f"| {NAMES.get(m, m)} | {' | '.join(ps)} | not run | | | |")
            continue
        r = json.loads(path.read_text())
        lap = f"{r['lap_time_s']:.1f} s" if r.get("finished") else "DNF"
        note = ("finished" if r.get("finished") else
                f"{'stalled' if r.get('stalled') else 'stopped'} at {r['progress_m']:.0f} of "
                f"{r['lap_length_m']:.0f} m after {r['sim_time_s']:.0f} s")
        rows.append(f"| {NAMES.get(m, m)} | {' | '.join(ps)} | {lap} | {r['overtakes']} | {r['crashes']} | "
                    f"{note}, mean speed {r['ego_mean_speed_mps']:.1f} m/s, {_stall(r)} |")
    return "\n".join(rows)


def endurance_drawn_table(results: pathlib.Path, track: str = "thunderhill") -> str:
    """Endurance laps with drawn rivals (`nnod-endurance --rival-draw K`): one row per method,
    its laps over the draw seeds found in <results>/endurance_drawn/endurance_<track>_<m>_draw<K>.json."""
    rows = ["| method | draw seeds | lap times | overtakes (each seed) | crashes (each seed) | finished |",
            "|---|---|---|---|---|---|"]
    folder = results / "endurance_drawn"
    for m in ("neural_nod", "mlp_ig", "e2e_bc", "game"):
        runs = sorted(folder.glob(f"endurance_{track}_{m}_draw*.json"),
                      key=lambda f: int(f.stem.rsplit("draw", 1)[1]))
        if not runs:
            rows.append(f"| {NAMES.get(m, m)} | not run | | | | |")
            continue
        rs = [json.loads(f.read_text()) for f in runs]
        seeds = ", ".join(str(r["rivals"]["draw_seed"]) for r in rs)
        laps = ", ".join(f"{r['lap_time_s']:.1f} s" if r.get("finished") else "DNF" for r in rs)
        ov = [r["overtakes"] for r in rs]
        mean_ov = sum(ov) / len(ov)
        cr = [r["crashes"] for r in rs]
        rows.append(f"| {NAMES.get(m, m)} | {seeds} | {laps} | {', '.join(map(str, ov))} (mean {mean_ov:.1f}) | "
                    f"{', '.join(map(str, cr))} | {sum(bool(r.get('finished')) for r in rs)} / {len(rs)} |")
    return "\n".join(rows)


def _paired_rows(doc: dict, first: str) -> list[str]:
    """Table rows `| first | method | SR | OR | AELD | collisions / off-tracks | McNemar p |` of one
    nnod-eval report, in ORDER."""
    mc = doc.get("mcnemar_vs_neural_nod", {})
    rows = []
    for m in [m for m in ORDER if m in doc["methods"]]:
        r, t = doc["methods"][m]["metrics"], mc.get(m)
        rows.append(f"| {first} | {NAMES.get(m, m)} | "
                    f"{_pct(r['SR'], r['SR_ci95'])} | {_pct(r['OR'], r['OR_ci95'])} | "
                    f"{r['AELD_mean']:.1f} +- {r['AELD_std']:.1f} | {r['n_collided']} / {r['n_off_track']} | "
                    + ("-" if t is None else f"{t['SR']['p']:.2g} / {t['OR']['p']:.2g}") + " |")
    return rows


def _stall(cfg: dict) -> str:
    """The ego planners' stall stop of a run's config (runs from before the option: 0)."""
    return f"ego stall stop {cfg.get('stall_stop', 0)}"


_PAIRED_HEAD = ("| {first} | method | SR [95 % CI] | OR [95 % CI] | AELD (m, mean +- std) | collisions / off-tracks | "
                "McNemar p vs Neural NOD (SR / OR) |\n|---|---|---|---|---|---|---|")


def settled_table(results: pathlib.Path) -> str:
    """Passing from following (`nnod-eval --start settled`): one row per track and method from
    <results>/settled/eval_settled_<track>.json: SR / OR with intervals, AELD, collisions /
    off-tracks and the McNemar p-values against Neural NOD on the same trials."""
    runs = sorted((results / "settled").glob("eval_settled_*.json"))
    head = _PAIRED_HEAD.format(first="track")
    if not runs:
        return head + "\n| (not run: no settled/eval_settled_<track>.json) | | | | | | |"
    rows = []
    for f in runs:
        doc = json.loads(f.read_text())
        cfg = doc.get("config", {})
        if not rows:
            rows += [f"Protocol: {cfg.get('trials', '?')} paired trials per track (the id rivals of seed "
                     f"{cfg.get('seed', '?')}, each start made settled), races of {cfg.get('duration', '?')} s; "
                     "Wilson 95 % intervals; exact McNemar tests on the paired outcomes.\n", head]
        rows += _paired_rows(doc, f"{cfg.get('track', f.stem.removeprefix('eval_settled_'))}, {_stall(cfg)}")
    return "\n".join(rows)


def heldout_table(results: pathlib.Path) -> str:
    """The id setting on starts and circuits nothing was tuned on (<results>/heldout/*.json,
    `nnod-eval --setting id` with another trial seed or track): one row per run and method, the
    run named by its track, trial seed and number of trials."""
    runs = sorted((results / "heldout").glob("eval_*.json"))
    head = _PAIRED_HEAD.format(first="track, trial seed, trials")
    if not runs:
        return head + "\n| (not run: no heldout/eval_*.json) | | | | | | |"
    rows = ["Protocol: the id setting (rival block U[0, 30], its lane preference drawn), every method the "
            "same trials within a run; Wilson 95 % intervals; exact McNemar tests on the paired outcomes.\n", head]
    for f in runs:
        doc = json.loads(f.read_text())
        cfg = doc.get("config", {})
        rows += _paired_rows(doc, f"{cfg.get('track', '?')}, seed {cfg.get('seed', '?')}, {cfg.get('trials', '?')} "
                                  f"x {cfg.get('duration', '?')} s, {_stall(cfg)}")
    return "\n".join(rows)


def lap_table(results: pathlib.Path, names=("laps_game.json", "laps_learned.json")) -> str:
    """Solo laps: one row per named track, then the random circuits summarised per scale. A lap
    is clean without off-tracks and stalls; the recoveries column counts the times the stall
    creep (or reverse gear) got a crawling car going again, which a clean lap can hide."""
    path = results / names[0]
    head = ("| track | method | speed scale | lap time | limit lap time | ratio | off-tracks | stalls | "
            "fallbacks | recoveries (creep / reverse) | min speed (m/s) |\n|---|---|---|---|---|---|---|---|---|---|---|")
    if not path.is_file():
        return head + f"\n| (not run: {path} missing) | | | | | | | | | | |"
    rec = lambda g: f"{sum(r.get('stall_recoveries', 0) or 0 for r in g)} / {sum(r.get('reverse_recoveries', 0) or 0 for r in g)}"
    rows = json.loads(path.read_text())["rows"]
    for extra in names[1:]:
        if (results / extra).is_file():
            rows += json.loads((results / extra).read_text())["rows"]
    out = [head]
    fmt = lambda x, f="{:.1f}": "-" if x is None else f.format(x)
    for r in sorted((r for r in rows if not r["track"].startswith("random:")),
                    key=lambda r: (r["method"], r["speed_scale"], r["track"].lower())):
        lap = f"{r['lap_time_s']:.1f} s" if r["finished"] else f"DNF ({r['progress_m']:.0f} m)"
        out.append(f"| {r['track']} | {r['method']} | {r['speed_scale']:g} | {lap} | {r['limit_lap_time_s']:.1f} s | "
                   f"{fmt(r['ratio_to_limit'], '{:.3f}')} | {r['off_tracks']} | {r['stalls']} | "
                   f"{r.get('fallbacks', '-')} | {rec([r])} | {r['min_speed_mps']:.1f} |")
    rnd = [r for r in rows if r["track"].startswith("random:")]
    for (m, v) in sorted({(r["method"], r["speed_scale"]) for r in rnd}):
        g = [r for r in rnd if (r["method"], r["speed_scale"]) == (m, v)]
        ok = [r for r in g if r["finished"] and r["stalls"] == 0 and r["off_tracks"] == 0]
        ratios = [r["ratio_to_limit"] for r in g if r["finished"]]
        rr = f"{min(ratios):.3f}-{max(ratios):.3f}" if ratios else "-"
        out.append(f"| {len(g)} random circuits: {len(ok)} clean laps | {m} | {v:g} | | | {rr} | "
                   f"{sum(r['off_tracks'] for r in g)} | {sum(r['stalls'] for r in g)} | "
                   f"{sum(r.get('fallbacks', 0) or 0 for r in g)} | {rec(g)} | {min(r['min_speed_mps'] for r in g):.1f} |")
    return "\n".join(out)


def seed_table(results: pathlib.Path, setting: str = "id") -> str:
    """Training seeds on the same trials: one row per method and seed (seed 0 = the shipped
    checkpoints, eval_<setting>_100.json; seed k = seeds/eval_<setting>_100_seed<k>.json and
    seeds/eval_<setting>_100_seed<k>_<methods>.json, a seed's other methods raced apart), then the
    mean and range over the seeds a method has. McNemar p vs Neural NOD within each seed's file."""
    files = {0: [results / f"eval_{setting}_100.json"]}
    for p in sorted((results / "seeds").glob(f"eval_{setting}_100_seed*.json")):
        if m := re.fullmatch(rf"eval_{setting}_100_seed(\d+)(_\w+)?\.json", p.name):
            files.setdefault(int(m.group(1)), []).append(p)
    docs = {}
    for k, paths in sorted(files.items()):
        for p in (p for p in paths if p.is_file()):
            d = json.loads(p.read_text())
            doc = docs.setdefault(k, {"config": d.get("config", {}), "methods": {}, "mcnemar_vs_neural_nod": {}})
            doc["methods"].update({m: v for m, v in d["methods"].items() if m not in doc["methods"]})
            doc["mcnemar_vs_neural_nod"].update(d.get("mcnemar_vs_neural_nod", {}))
    head = ("| method | training seed | SR | OR | AELD (m) | McNemar p vs Neural NOD (SR / OR) |"
            "\n|---|---|---|---|---|---|")
    methods = [m for m in ORDER if sum(m in d["methods"] for d in docs.values()) > 1]
    if not methods:
        return head + f"\n| (not run: fewer than two seeds of {setting} in {results}) | | | | | |"
    trials = {d.get("config", {}).get("trials", "?") for d in docs.values()}
    stalls = {_stall(d.get("config", {})) for d in docs.values()}
    rows = [f"Protocol: the same {'/'.join(map(str, sorted(trials, key=str)))} paired trials for every seed "
            f"(setting {setting}; {' / '.join(sorted(stalls))}); seed 0 is the shipped checkpoint.\n", head]
    for m in methods:
        got = [(k, d) for k, d in docs.items() if m in d["methods"]]
        for k, d in got:
            r, t = d["methods"][m]["metrics"], d.get("mcnemar_vs_neural_nod", {}).get(m)
            mcn = "-" if t is None else f"{t['SR']['p']:.2g} / {t['OR']['p']:.2g}"
            rows.append(f"| {NAMES.get(m, m)} | {k} | {_pct(r['SR'])} | {_pct(r['OR'])} | {r['AELD_mean']:.1f} | {mcn} |")
        col = lambda key: [d["methods"][m]["metrics"][key] for _, d in got]  # noqa: E731
        rng = lambda xs, f: f"{f(sum(xs) / len(xs))} ({f(min(xs))} to {f(max(xs))})"  # noqa: E731
        pct = lambda x: f"{100 * x:.0f} %"  # noqa: E731
        rows.append(f"| **{NAMES.get(m, m)}, mean (range) of {len(got)} seeds** | | {rng(col('SR'), pct)} | "
                    f"{rng(col('OR'), pct)} | {rng(col('AELD_mean'), lambda x: f'{x:.1f}')} | |")
    return "\n".join(rows)


def replace_block(text: str, name: str, body: str) -> str:
    start, end = f"<!-- table:{name} -->", f"<!-- /table:{name} -->"
    pat = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    if not pat.search(text):
        raise ValueError(f"no {start} ... {end} block in the document")
    return pat.sub(lambda _: f"{start}\n{body}\n{end}", text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="nnod-report", description=__doc__.split("\n")[0])
    ap.add_argument("--results", default="docs/results")
    ap.add_argument("--doc", default="docs/RESULTS.md")
    args = ap.parse_args(argv)
    results, doc = pathlib.Path(args.results), pathlib.Path(args.doc)
    try:
        text = doc.read_text()
        for setting in PAPER:
            text = replace_block(text, setting, eval_table(results, setting))
        text = replace_block(text, "endurance", endurance_table(results))
        if "<!-- table:endurance_drawn -->" in text:  # optional, as the lap table
            text = replace_block(text, "endurance_drawn", endurance_drawn_table(results))
        if "<!-- table:settled -->" in text:  # optional, as the lap table
            text = replace_block(text, "settled", settled_table(results))
        if "<!-- table:heldout -->" in text:  # optional, as the lap table
            text = replace_block(text, "heldout", heldout_table(results))
        if "<!-- table:laps -->" in text:  # optional: a document may leave the lap table out
            text = replace_block(text, "laps", lap_table(results))
        for setting in PAPER:  # optional, as the lap table: seeds_id, seeds_noisy_data, ...
            if f"<!-- table:seeds_{setting} -->" in text:
                text = replace_block(text, f"seeds_{setting}", seed_table(results, setting))
    except (OSError, ValueError) as e:
        print(f"nnod-report: {doc}: {e}", file=sys.stderr)
        return 2
    doc.write_text(text)
    print(f"nnod-report: tables of {doc} rewritten from {results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
