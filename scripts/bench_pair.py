#!/usr/bin/env python3
"""Pairs two `hestia bench` runs' results.csv: the same planner before and after a change.

    python3 scripts/bench_pair.py BEFORE/results.csv AFTER/results.csv [--repetition 0]

For each planner in both runs, the headline CR after minus before at 5, 15 and 30 views,
paired per mesh (each mesh's mean over its positions; an episode that ended sooner counts
its last view), with a 95% bootstrap interval over meshes (* when it excludes 0), as
`hestia bench` pairs planners within one run. Meshes without a CR (nothing above 1 m) are
left out. Also per planner and run: crash episodes, crossing transits and metres flown.
"""
import argparse
import collections
import csv
import random

VIEWS = (5, 15, 30)


def load(path, repetition):
    """planner -> {(mesh, tx, ty): {view: row}} for one repetition."""
    runs = collections.defaultdict(dict)
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["repetition"] == repetition:
                key = (r["mesh"], r["tx"], r["ty"])
                runs[r["planner"]].setdefault(key, {})[int(r["view"])] = r
    return runs


def per_mesh(episodes, view):
    """mesh -> mean headline CR over its positions at `view`."""
    per = collections.defaultdict(list)
    for (mesh, _, _), views in episodes.items():
        row = views.get(view) or views[max(views)]
        if row["cr"] != "":
            per[mesh].append(float(row["cr"]))
    return {m: sum(x) / len(x) for m, x in per.items()}


def paired(after, before, rounds=10000, seed=1):
    meshes = sorted(set(after) & set(before))
    d = [after[m] - before[m] for m in meshes]
    rng = random.Random(seed)
    means = sorted(sum(rng.choice(d) for _ in d) / len(d) for _ in range(rounds))
    lo, hi = means[int(0.025 * rounds)], means[int(0.975 * rounds)]
    star = " *" if lo > 0 or hi < 0 else ""
    return f"{sum(d) / len(d):+.2f} [{lo:+.2f}, {hi:+.2f}]{star}"


def flights(episodes):
    crashes = sum(any(v["crash"] == "1" for v in e.values()) for e in episodes.values())
    crossings = sum(int(v["crossings"] or 0) for e in episodes.values() for v in e.values())
    metres = sum(float(v["route_m"] or 0) for e in episodes.values() for v in e.values())
    return f"{len(episodes)} episodes, {crashes} with a crash, {crossings} crossing transits, {metres / len(episodes):.1f} m flown each"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--repetition", default="0")
    a = ap.parse_args()
    before, after = load(a.before, a.repetition), load(a.after, a.repetition)
    for planner in sorted(set(before) & set(after)):
        cells = [f"{v} views {paired(per_mesh(after[planner], v), per_mesh(before[planner], v))}" for v in VIEWS]
        print(f"{planner}, after minus before: " + "; ".join(cells))
        print(f"  before: {flights(before[planner])}")
        print(f"  after:  {flights(after[planner])}")


if __name__ == "__main__":
    main()
