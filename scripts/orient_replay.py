#!/usr/bin/env python3
"""Replays the orientation search on the hypothesis scores that `examples/orient_dump.rs` wrote,
under other ranking scores, and counts the shapes whose kept hypothesis is far from the truth.

    python3 scripts/orient_replay.py DUMP.jsonl:facing [DUMP.jsonl:any ...]

Each argument is a dump and the search it replays (`facing`: the given up axis, `any`: up
unknown). The replay follows `tm_pipeline::orient`: the coarse scores rank the hypotheses (with
`facing`, every principal axis is added when no upright turn's uncovered tails are below 0.3),
and a close call (runner-up within 1.15x, more than 60 degrees away) is decided by the fine
scores of the three best distinct hypotheses. The refinement is not replayed.
"""
import json
import math
import sys

UPRIGHT_SCORE = 0.3
DOUBT_MARGIN = 1.15
CLOSE_CALLS = 3
DISTINCT_DEG = 60.0

RULES = {
    "tail (shape's + half the reference's)": lambda p: p["su"] + 0.5 * p["ru"],
    "Chamfer of the reference on the shape": lambda p: p["ros"],
    "Chamfer x shape's tail^0.25 (shipped)": lambda p: p["ros"] * max(p["su"], 1e-30) ** 0.25,
}


def angle(a, b):
    trace = sum(a[r][c] * b[r][c] for r in range(3) for c in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0))))


def replay(shape, search, rank):
    hyps = [h for h in shape["hypotheses"] if h["kind"] == search]
    if search == "facing" and min(h["coarse"]["uncovered"] for h in hyps) >= UPRIGHT_SCORE:
        hyps += [h for h in shape["hypotheses"] if h["kind"] == "any" and all(angle(h["rotation"], q["rotation"]) > 1.0 for q in hyps)]
    distinct = []
    for h in sorted(hyps, key=lambda h: rank(h["coarse"])):
        if all(angle(h["rotation"], d["rotation"]) > DISTINCT_DEG for d in distinct):
            distinct.append(h)
    kept = distinct[0]
    if len(distinct) > 1 and rank(distinct[1]["coarse"]) / rank(kept["coarse"]) < DOUBT_MARGIN:
        kept = min(distinct[:CLOSE_CALLS], key=lambda h: rank(h["fine"]))
    return kept["off"]


def main():
    runs = []
    for arg in sys.argv[1:]:
        path, _, search = arg.rpartition(":")
        with open(path) as f:
            runs.append((path, search, [json.loads(line) for line in f if line.strip()]))
    searches = sum(len(shapes) for _, _, shapes in runs)
    print(f"{searches} searches")
    for name, rank in RULES.items():
        offs = [(path, s["pair"], s["side"], replay(s, search, rank)) for path, search, shapes in runs for s in shapes]
        gross = [(p, pair, side, round(off)) for p, pair, side, off in offs if off > 90.0]
        print(f"{name}: {len(gross)} more than 90 degrees off, {sum(1 for o in offs if o[3] > 50.0)} more than 50: {gross}")


if __name__ == "__main__":
    main()
