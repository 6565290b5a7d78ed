"""Rankings replayed offline from recorded candidates (a probe's candidates.jsonl or probe.py's output).

    PYTHONPATH=. python docs/results/cost_ranking/variants/replay.py FILE [--weights]

Per cost: how often the candidate it ranks first succeeds, with and without the goal-image
prior at the planner's weight 1, and the mean rank correlation with the real error. With
``--weights``: L2 with the prior's grasp and target weights set apart (a target weight of
1e6 holds the target at the proposals' centre), and the centre kept unless the best
candidate's predicted cost is lower by a margin.
"""
import argparse
import json

import numpy as np
from scipy.stats import spearmanr

from planner.semantic import with_prior


def tasks(path: str) -> list[list[dict]]:
    by_seed: dict[int, list[dict]] = {}
    for line in open(path):
        row = json.loads(line)
        if "predicted" in row:  # a probe's candidates.jsonl
            row = {**row, "orig_l2": row["predicted"]["l2"], "real_l2": row["real"]["l2"]}
        by_seed.setdefault(row["seed"], []).append(row)
    return [sorted(c, key=lambda r: r["candidate"]) for _, c in sorted(by_seed.items())]


def first_ranked(candidates: list[dict], cost: str, grasp_weight: float, target_weight: float,
                 margin: float = 0.0) -> tuple[dict, float]:
    """The first-ranked candidate (the centre, candidate 0, unless beaten by ``margin``) and the rank correlation."""
    predicted = np.array([c[cost] for c in candidates])
    thetas = np.array([c["theta"] for c in candidates])
    scale = float(np.median(predicted))
    objective = with_prior(predicted, thetas, thetas[0, :2], grasp_weight, scale)
    objective = with_prior(objective, thetas[:, 2:], thetas[0, 2:4], target_weight, scale)
    best = int(np.argmin(objective))
    if margin and not predicted[best] < (1 - margin) * predicted[0]:
        best = 0
    errors = [max(c["moved_object_error"], c["max_other_error"]) for c in candidates]
    return candidates[best], spearmanr(objective, errors).statistic


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("file")
    parser.add_argument("--weights", action="store_true")
    args = parser.parse_args()
    found = tasks(args.file)
    print(f"{args.file}: {len(found)} tasks; the centre succeeds on {sum(c[0]['success'] for c in found)}")

    def line(label: str, *ranking) -> None:
        picked = [first_ranked(c, *ranking) for c in found]
        print(f"  {label:34s} {sum(p['success'] for p, _ in picked):2d}/{len(found)}  "
              f"rho {np.nanmean([r for _, r in picked]):+.2f}")

    costs = [k for k, v in found[0][0].items() if k.startswith(("l1_", "l2_", "orig", "real")) and isinstance(v, float)]
    for cost in costs:
        for weight in (0, 1):
            line(f"{cost} prior {weight}", cost, weight, weight)
    if args.weights:
        for grasp_weight in (0, 1, 1e6):
            for target_weight in (0, 1, 4, 1e6):
                line(f"orig_l2 grasp {grasp_weight:g} target {target_weight:g}", "orig_l2", grasp_weight, target_weight)
        for margin in (0.05, 0.1, 0.2, 0.5):
            line(f"orig_l2 centre unless {margin:.0%} lower", "orig_l2", 0, 0, margin)


if __name__ == "__main__":
    main()
