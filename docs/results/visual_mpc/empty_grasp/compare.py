"""Two semantic runs of the same tasks, task by task: where an action's fingers closed on
nothing and what changed.
    PYTHONPATH=. python docs/results/visual_mpc/empty_grasp/compare.py NEW/results.jsonl OLD/results.jsonl [PROPOSALS/results.jsonl]"""
import json, sys

from benchmarks.planner_pairs import stop_kind


def load(path, planner="semantic"):
    return {r["seed"]: r for r in map(json.loads, open(path)) if r["planner"] == planner}


new, old = load(sys.argv[1]), load(sys.argv[2])
proposals = load(sys.argv[3], "proposals") if len(sys.argv) > 3 else {}
print("| seed | before | with the rule | held, per action | moved-object error per action (cm) | goal image alone | stop |")
print("|---|---|---|---|---|---|---|")
empty = 0
for seed in sorted(new):
    n, o = new[seed], old[seed]
    held = [a.get("held") for a in n["after_actions"]]
    empty += False in held
    if n["success"] != o["success"] or False in held:
        errors = [round(a["moved_object_error"] * 100, 1) for a in n["after_actions"]]
        print(f"| {seed} | {o['success']} ({len(o['after_actions'])}) | {n['success']} ({len(n['after_actions'])}) | "
              f"{held} | {errors} | {proposals[seed]['success'] if proposals else '-'} | {stop_kind(n['stop_reason'])} |")
print(f"\nwith the rule {sum(r['success'] for r in new.values())}/{len(new)}, before "
      f"{sum(old[s]['success'] for s in new)}/{len(new)}"
      + (f", goal image alone {sum(proposals[s]['success'] for s in new)}/{len(new)}" if proposals else "")
      + f"; runs with an empty grasp: {empty}")
