"""Two planners compared task by task, read from benchmark runs: where each one's first
action succeeded and the other's did not, what later actions rescued or undid, how the
failed runs ended, and whether the difference in success is more than chance (an exact
sign test on the tasks only one of them reached).

    python -m benchmarks.planner_pairs RUN/results.jsonl [RUN2/results.jsonl ...] [--planners semantic,proposals]

RUN is ``benchmarks.visual_mpc``: every semantic action is judged on simulator truth
(``after_actions``). Tasks are paired by seed within each file; several files (seed sets)
add up.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

from scipy.stats import binomtest


@dataclass
class PlannerRecord:
    """What one planner did over the paired tasks: seeds per outcome."""

    success: list[int] = field(default_factory=list)
    first_success: list[int] = field(default_factory=list)
    rescued: list[int] = field(default_factory=list)  # first action missed, the run succeeded
    undone: list[int] = field(default_factory=list)  # some action reached the goal, the run failed
    failures_by_stop: dict[str, list[int]] = field(default_factory=dict)


def stop_kind(reason: str) -> str:
    """A run's stop reason without its numbers."""
    for marker, kind in (("predicted cost", "predicted-gain stop"), ("looks like the goal", "looks like the goal"),
                         ("did not fall", "observed cost did not fall"), ("step budget", "step budget used"),
                         ("heap looks empty", "heap looks empty")):
        if marker in reason:
            return kind
    return reason


def record(rows: list[dict]) -> PlannerRecord:
    out = PlannerRecord()
    for row in rows:
        seed, actions = row["seed"], row["after_actions"]
        if row["success"]:
            out.success.append(seed)
        if actions and actions[0]["success"]:
            out.first_success.append(seed)
        elif row["success"]:
            out.rescued.append(seed)
        if not row["success"]:
            if any(a["success"] for a in actions):
                out.undone.append(seed)
            out.failures_by_stop.setdefault(stop_kind(row["stop_reason"]), []).append(seed)
    return out


def paired_rows(paths: list[Path], planners: tuple[str, str]) -> dict[str, list[dict]]:
    """Each planner's rows of the seeds both ran, in the order of ``paths`` and seed."""
    paired = {p: [] for p in planners}
    for path in paths:
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        by_planner = {p: {r["seed"]: r for r in rows if r["planner"] == p} for p in planners}
        for seed in sorted(set.intersection(*(set(by_planner[p]) for p in planners))):
            for p in planners:
                paired[p].append(by_planner[p][seed])
    return paired


def summary(paths: list[Path], planners: tuple[str, str]) -> str:
    paired = paired_rows(paths, planners)
    n = len(paired[planners[0]])
    if not n:
        raise ValueError(f"{', '.join(map(str, paths))}: no task that both {planners[0]} and {planners[1]} ran")
    records = {p: record(rows) for p, rows in paired.items()}
    a, b = (records[p] for p in planners)
    lines = [f"{n} tasks that both ran ({', '.join(map(str, paths))})", "",
             "| | " + " | ".join(planners) + " |", "|---|---|---|"]
    rows = (("success", lambda r: r.success), ("first action succeeded", lambda r: r.first_success),
            ("first action missed, rescued later", lambda r: r.rescued),
            ("a reached goal undone later", lambda r: r.undone))
    for label, seeds in rows:
        lines.append(f"| {label} | {len(seeds(a))} | {len(seeds(b))} |")
    for kind in sorted(set(a.failures_by_stop) | set(b.failures_by_stop)):
        lines.append(f"| failed, ended by: {kind} | {len(a.failures_by_stop.get(kind, []))} | "
                     f"{len(b.failures_by_stop.get(kind, []))} |")
    only = [sorted(set(x.first_success) - set(y.first_success)) for x, y in ((a, b), (b, a))]
    wins = [len(set(x.success) - set(y.success)) for x, y in ((a, b), (b, a))]
    chance = binomtest(wins[0], sum(wins)).pvalue if sum(wins) else 1.0
    lines += ["", f"First action succeeded for {planners[0]} only: {len(only[0])} {only[0]}", "",
              f"First action succeeded for {planners[1]} only: {len(only[1])} {only[1]}", "",
              f"Success {len(a.success)}/{n} ({100 * len(a.success) / n:.1f} %) against {len(b.success)}/{n} "
              f"({100 * len(b.success) / n:.1f} %): {100 * (len(a.success) - len(b.success)) / n:+.1f} points", "",
              f"Reached by one planner only: {planners[0]} {wins[0]}, {planners[1]} {wins[1]} "
              f"(exact two-sided sign test: p = {chance:.3f})"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, nargs="+", help="results.jsonl of benchmarks.visual_mpc runs")
    parser.add_argument("--planners", default="semantic,proposals", help="the two planners to pair, comma-separated")
    args = parser.parse_args()
    planners = tuple(p.strip() for p in args.planners.split(","))
    if len(planners) != 2:
        parser.error(f"--planners {args.planners!r}: expected two names, e.g. semantic,proposals")
    for path in args.results:
        if not path.is_file():
            parser.error(f"{path}: no such file; give a benchmarks.visual_mpc run's results.jsonl")
    try:
        print(summary(args.results, planners))
    except ValueError as error:
        raise SystemExit(str(error)) from None


if __name__ == "__main__":
    main()
