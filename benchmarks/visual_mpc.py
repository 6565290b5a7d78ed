"""Visual-MPC benchmark: success on a fixed set of make-goal tasks, planners vs baselines.

    python -m benchmarks.visual_mpc --out outputs/bench_mpc [--checkpoint CKPT]

Tasks are make-goal's from seeds 1000.. (``--first-seed``; 20 by default). For every task it runs the
planners named by --planners in the same process and run, plus three baselines:
``random`` (actions from the planners' initial distribution, no model), ``oracle``
(the scripted semantic action that made the goal: the upper bound) and
``oracle-perturbed`` (that action with its grasp point and target each moved 1 cm in
a seeded random direction: the task's tolerance; ``oracle-perturbed-grasp`` and
``oracle-perturbed-target``, named in --planners, move only one of them). Planner
names: ``semantic`` (goal-image proposals + model, with the goal-image prior of ``--prior-weight``),
``semantic-uniform`` (uniform proposals + model, no prior),
``proposals`` (the goal image's central proposal, no model), ``cem``, ``icem`` (on the first
``--sequence-tasks`` tasks; ``random`` on the first ``--random-tasks``). It prints and
writes success rate, success after the first action (each semantic run is judged on
simulator truth after every action, kept per row in ``after_actions`` with the pixels
still differing from the goal, the plan's predicted cost, the observed cost before and
after it and, for a model's plan, the squared error of its predicted end state against the
observed one), the moved object's final error, planning time per
replanning and model rollouts per replanning. ``--optimiser-budgets`` adds the iCEM-vs-CEM comparison
at equal final cost: both optimisers on the same first planning problem of each task
at several sample budgets, reporting the predicted cost each reaches.
An interrupted benchmark resumes: finished runs (OUT/results.jsonl) and budget
comparisons (OUT/optimiser_budgets.jsonl) are read back, not repeated.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.machine import invocation, machine as describe_machine, machine_record
from collect.files import recorded_path
from collect.hierarchy import SemanticAction
from planner.cli import add_planning_flags, planning_config
from planner.goals import (PERTURBED_PARTS, GoalError, judge, make_goal, perturbed_action, read_goal_image,
                           read_goal_json, run_semantic_action, start_episode)
from planner.mpc import MPCConfig, VisualMPC
from planner.optim import ICEM, cem
from planner.run import load_planning_model
from sim.env import PandaHeapEnv


def goals(env: PandaHeapEnv, out: Path, seeds: list[int], skip_unusable: bool = False) -> dict[int, tuple[Path, dict]]:
    """Goal image and goal.json per seed, made under OUT/goals/ or read back; with
    ``skip_unusable``, a seed without a usable goal is left out (and said) instead of an error."""
    made = {}
    for seed in tqdm(seeds, desc="goals", unit="task"):
        path = out / "goals" / str(seed) / "goal.png"
        goal = read_goal_json(path) if path.is_file() else None
        try:
            made[seed] = (path, goal if goal is not None else make_goal(env, seed, path))
        except GoalError as error:
            if not skip_unusable:
                raise
            tqdm.write(f"left out: {error}")
    return made


def run_task(env, model, planner: str, goal_path: Path, goal: dict, cfg: MPCConfig) -> dict:
    """One task with ``planner`` (a label: oracle, or cfg.planner with a variant suffix)."""
    started = time.perf_counter()
    if planner.startswith("oracle"):
        action = SemanticAction.from_json(goal["action"])
        if planner != "oracle":
            part = planner.removeprefix("oracle-perturbed").removeprefix("-")
            action = perturbed_action(action, goal["seed"], parts=(part,) if part else PERTURBED_PARTS)
        start_episode(env, goal["seed"])
        frames = run_semantic_action(env, action)
        plan_seconds, rollouts, steps, after_actions, stop_reason = [], [], len(frames), [], "scripted"
    else:
        image = read_goal_image(goal_path, env.config.image_size)
        trajectory = VisualMPC(env, model, image, cfg, observe=lambda: judge(env, goal)).run(goal["seed"])
        plan_seconds, rollouts, steps = trajectory.plan_seconds, trajectory.rollouts, len(trajectory.actions) - 1
        after_actions = [{"differing_pixels": a["differing_pixels_after"],
                          **{k: a[k] for k in ("predicted_cost", "observed_cost_before", "observed_cost_after", "held")},
                          **{k: a[k] for k in ("predicted_final_error",) if k in a},
                          **{k: a["observed"][k] for k in ("success", "moved_object_error", "max_other_error")}}
                         for a in trajectory.semantic_actions if "observed" in a]
        stop_reason = trajectory.stop_reason
    verdict = judge(env, goal)
    return {"planner": planner, "seed": goal["seed"], "success": verdict["success"],
            "moved_object_error": verdict["moved_object_error"], "max_other_error": verdict["max_other_error"],
            "steps": steps, "plan_seconds": plan_seconds, "rollouts": rollouts, "after_actions": after_actions,
            "stop_reason": stop_reason, "wall_seconds": time.perf_counter() - started}


def optimiser_budgets(env, model, goal_path: Path, goal: dict, cfg: MPCConfig, budgets: list[int]) -> list[dict]:
    """CEM and iCEM on the first planning problem of a task: predicted cost reached per budget."""
    mpc = VisualMPC(env, model, read_goal_image(goal_path, env.config.image_size), cfg)
    frames, actions = start_episode(env, goal["seed"])
    state = env.ee_state()

    def score(candidates):
        predicted = mpc.imagination.rollouts(np.stack(frames), np.stack(actions), mpc.expand(candidates), state)
        return mpc.cost(predicted).numpy()

    mean, std = mpc.initial_distribution()
    rows = []
    for budget in budgets:
        for name in ("cem", "icem"):
            rng = np.random.default_rng(goal["seed"])
            if name == "cem":
                result = cem(score, mean, std, mpc.low, mpc.high, replace(cfg.cem, samples=budget), rng)
            else:
                result = ICEM(replace(cfg.icem, samples=budget), mean, std, mpc.low, mpc.high, rng).plan(score)
            rows.append({"seed": goal["seed"], "optimiser": name, "samples": budget, "rollouts": result.rollouts,
                         "predicted_cost": result.cost})
    return rows


def table(rows: list[dict], planners: list[str]) -> str:
    lines = ["| planner | tasks | success | success after the first action | moved-object error (cm) | "
             "planning s / replan | rollouts / replan |", "|---|---|---|---|---|---|---|"]
    for planner in planners:
        mine = [r for r in rows if r["planner"] == planner]
        if not mine:
            continue
        wins = sum(r["success"] for r in mine)
        error = np.array([r["moved_object_error"] for r in mine]) * 100
        seconds = [s for r in mine for s in r["plan_seconds"]]
        rollouts = [n for r in mine for n in r["rollouts"]]
        judged = [r["after_actions"] for r in mine if r.get("after_actions")]
        first = f"{sum(a[0]['success'] for a in judged)}/{len(judged)}" if judged else "-"
        lines.append(f"| {planner} | {len(mine)} | {wins}/{len(mine)} ({100 * wins / len(mine):.0f}%) | {first} | "
                     f"{np.median(error):.1f} median, {error.mean():.1f} mean | "
                     f"{np.mean(seconds) if seconds else 0:.1f} | {np.mean(rollouts) if rollouts else 0:.0f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="VP-GO checkpoint (default: the shipped model)")
    parser.add_argument("--out", default="outputs/bench_visual_mpc")
    parser.add_argument("--tasks", type=int, default=20, help="goal tasks, seeds FIRST_SEED ..")
    parser.add_argument("--first-seed", type=int, default=1000, help="the first task's seed")
    parser.add_argument("--planners", default="semantic,semantic-uniform,proposals,cem,icem",
                        help="comma-separated: semantic, semantic-uniform, proposals, cem, icem, "
                             "oracle-perturbed-grasp, oracle-perturbed-target; random, oracle and oracle-perturbed "
                             "always run")
    parser.add_argument("--sequence-tasks", type=int, default=None,
                        help="run cem/icem on only the first N tasks (they cost far more per task)")
    parser.add_argument("--random-tasks", type=int, default=None,
                        help="random baseline on the first N tasks only (default: all; each runs the whole step budget)")
    parser.add_argument("--sequence-samples", type=int, default=None, help="cem/icem samples (default 200)")
    add_planning_flags(parser)
    parser.add_argument("--optimiser-budgets", default="", help="e.g. 25,50,100,200: iCEM vs CEM at equal cost")
    parser.add_argument("--optimiser-tasks", type=int, default=3)
    args = parser.parse_args()

    out = Path(args.out)
    env = PandaHeapEnv()
    model, checkpoint, context = load_planning_model(args.checkpoint, MPCConfig.device, env.config.image_size)
    cfg = planning_config(args, context=context)
    if args.sequence_samples:
        cfg = replace(cfg, cem=replace(cfg.cem, samples=args.sequence_samples),
                      icem=replace(cfg.icem, samples=args.sequence_samples))
    seeds = list(range(args.first_seed, args.first_seed + args.tasks))
    tasks = goals(env, out, seeds)
    named = [p for p in args.planners.split(",") if p]
    planners = list(dict.fromkeys(named + ["random", "oracle", "oracle-perturbed"]))  # a baseline named runs once
    limits = {"cem": args.sequence_tasks, "icem": args.sequence_tasks, "random": args.random_tasks}
    jobs = [(p, s) for p in planners for s in seeds if limits.get(p) is None or s < seeds[0] + limits[p]]
    rows = []
    results_path = out / "results.jsonl"
    done = {}
    if results_path.is_file():  # resume an interrupted benchmark
        done = {(r["planner"], r["seed"]): r for r in map(json.loads, results_path.read_text().splitlines())}
    with open(results_path, "a") as log:
        for planner, seed in tqdm(jobs, desc="visual MPC", unit="run"):
            if (planner, seed) in done:
                rows.append(done[(planner, seed)])
                continue
            name = planner.removesuffix("-uniform")
            proposals = "uniform" if planner.endswith("-uniform") else cfg.semantic.proposals
            planner_cfg = replace(cfg, planner=name, semantic=replace(cfg.semantic, proposals=proposals))
            row = run_task(env, model, planner, *tasks[seed], planner_cfg)
            rows.append(row)
            log.write(json.dumps(row) + "\n")
            log.flush()
    budget_rows = []
    if args.optimiser_budgets:
        budgets = [int(b) for b in args.optimiser_budgets.split(",")]
        budgets_path = out / "optimiser_budgets.jsonl"
        measured = {}
        if budgets_path.is_file():
            measured = {r["seed"]: r for r in map(json.loads, budgets_path.read_text().splitlines())}
        with open(budgets_path, "a") as log:
            for seed in seeds[: args.optimiser_tasks]:
                if seed not in measured or {r["samples"] for r in measured[seed]["rows"]} != set(budgets):
                    measured[seed] = {"seed": seed, "rows": optimiser_budgets(env, model, *tasks[seed], cfg, budgets)}
                    log.write(json.dumps(measured[seed]) + "\n")
                budget_rows += measured[seed]["rows"]
    env.close()

    machine = describe_machine()
    command = invocation()
    text = [f"Visual MPC on {args.tasks} make-goal tasks (seeds {seeds[0]}-{seeds[-1]}), model `{recorded_path(checkpoint)}`, "
            f"{machine}. Command: `{command}`", "", table(rows, planners)]
    if budget_rows:
        text += ["", "| optimiser | samples | rollouts per replan | predicted cost (mean over tasks) |", "|---|---|---|---|"]
        for budget in sorted({r["samples"] for r in budget_rows}):
            for name in ("cem", "icem"):
                mine = [r for r in budget_rows if r["samples"] == budget and r["optimiser"] == name]
                text.append(f"| {name} | {budget} | {mine[0]['rollouts']} | "
                            f"{np.mean([r['predicted_cost'] for r in mine]):.5f} |")
    print("\n".join(text))
    (out / "summary.md").write_text("\n".join(text) + "\n")
    (out / "summary.json").write_text(json.dumps({"command": command, "machine": machine_record(),
                                                  "precision": args.precision,
                                                  "checkpoint": recorded_path(checkpoint), "rows": rows,
                                                  "optimiser_budgets": budget_rows}, indent=1))


if __name__ == "__main__":
    main()
