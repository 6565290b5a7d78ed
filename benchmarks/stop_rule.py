"""What the predicted-gain stop would have done at other ratios, read from one benchmark run.

    python -m benchmarks.stop_rule RUN/results.jsonl [--ratios 0.8,1,1.2,1.5,2,inf]

RUN is ``benchmarks.visual_mpc``: every semantic action is judged on simulator truth and
kept with its plan's predicted cost and the observed cost of the frame it was planned
from. The stop with ratio r ends a run before action k >= 2 when predicted >= r x observed
(``MPCConfig.predicted_gain_ratio``) and action k - 1 held something. A plan does not depend on whether the stop was
tested, so the run's first k - 1 actions are what the stopped run would have done: each
ratio's success is read off without rerunning. A run made at ratio r0 stopped where r0 did,
so it answers exactly for ratios up to r0 only; ``--predicted-gain-ratio inf`` answers for all.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def stop_index(actions: list[dict], ratio: float) -> int | None:
    """The first action k >= 1 (0-based) that the stop at ``ratio`` would have vetoed, or None.
    An action whose fingers held nothing (``held`` False; runs before the empty-grasp rule
    lack the key) does not count for the stop, as in ``planner.mpc``."""
    for k in range(1, len(actions)):
        held, plan = actions[k - 1].get("held", True), actions[k]
        if held and plan["predicted_cost"] >= ratio * plan["observed_cost_before"]:
            return k
    return None


def stopped_outcome(row: dict, ratio: float) -> tuple[bool, int]:
    """(success, actions taken) of ``row``'s run had it stopped at ``ratio``."""
    actions = row["after_actions"]
    k = stop_index(actions, ratio)
    return (row["success"], len(actions)) if k is None else (actions[k - 1]["success"], k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="results.jsonl of a benchmarks.visual_mpc run")
    parser.add_argument("--ratios", default="0.8,0.9,1,1.1,1.2,1.5,2,inf")
    parser.add_argument("--planner", default="semantic")
    args = parser.parse_args()
    rows = [json.loads(line) for line in args.results.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["planner"] == args.planner and r["after_actions"]]
    if not rows:
        raise SystemExit(f"{args.results}: no {args.planner} rows with judged actions")
    if "predicted_cost" not in rows[0]["after_actions"][0]:
        raise SystemExit(f"{args.results}: rows lack predicted_cost (made before this benchmark recorded it)")
    print(f"{len(rows)} {args.planner} runs of {args.results}")
    print("| ratio | success | actions (mean) |\n|---|---|---|")
    for ratio in map(float, args.ratios.split(",")):
        outcomes = [stopped_outcome(r, ratio) for r in rows]
        wins = sum(s for s, _ in outcomes)
        print(f"| {ratio:g} | {wins}/{len(rows)} | {sum(n for _, n in outcomes) / len(rows):.2f} |")


if __name__ == "__main__":
    main()
