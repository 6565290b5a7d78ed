"""Does anything a run already knows tell a reached goal from a near miss where the
predicted-gain stop fires? Read from runs made without the stop (every plan's predicted
cost recorded): at the first action k >= 2 whose plan the 0.8 stop would have vetoed after
an action that held something, the action before it either reached the goal (the stop
protects it) or missed. Each signal's AUC is the chance that a reached goal scores higher
than a miss (0.5: no separation).
    PYTHONPATH=. python docs/results/visual_mpc/stop_rule/separation.py RUN/results.jsonl [RUN2/results.jsonl ...]"""
import json, sys

from scipy.stats import mannwhitneyu

from benchmarks.stop_rule import stop_index

RATIO = 0.8
SIGNALS = {
    "differing pixels after the action": lambda before, at: before["differing_pixels"],
    "the model's surprise at its end state (predicted_final_error)": lambda before, at: before.get("predicted_final_error"),
    "observed cost": lambda before, at: at["observed_cost_before"],
    "the action's observed / predicted cost (did it do what it promised?)":
        lambda before, at: at["observed_cost_before"] / before["predicted_cost"],
    "next plan's predicted / observed cost": lambda before, at: at["predicted_cost"] / at["observed_cost_before"],
}


def stop_events(paths):
    for path in paths:
        for row in map(json.loads, open(path)):
            actions = row["after_actions"] if row["planner"] == "semantic" else []
            k = stop_index(actions, RATIO)
            if k is not None:
                yield actions[k - 1], actions[k], row["success"]


def auc(values, labels):
    pos = [v for v, y in zip(values, labels) if y]
    neg = [v for v, y in zip(values, labels) if not y]
    return mannwhitneyu(pos, neg).statistic / (len(pos) * len(neg))


events = list(stop_events(sys.argv[1:]))
reached = [before["success"] for before, _, _ in events]
rescued = sum(final and not before["success"] for before, _, final in events)
undone = sum(before["success"] and not final for before, _, final in events)
print(f"{len(events)} stop events: {sum(reached)} at a reached goal (continuing undid {undone}), "
      f"{len(events) - sum(reached)} at a miss (continuing rescued {rescued})\n")
print("| signal | events | AUC, reached goal above miss |\n|---|---|---|")
for name, signal in SIGNALS.items():
    scored = [(signal(before, at), before["success"]) for before, at, _ in events]
    known = [(value, reached) for value, reached in scored if value is not None]
    print(f"| {name} | {len(known)} | {auc(*zip(*known)):.2f} |")
misses = [(before["moved_object_error"], final) for before, _, final in events if not before["success"]]
print()
for name, keep in (("under 7 cm", lambda e: e < 0.07), ("7 cm or more", lambda e: e >= 0.07)):
    group = [final for error, final in misses if keep(error)]
    print(f"misses {name} from the goal (simulator truth): {len(group)}, continuing rescued {sum(group)}")
