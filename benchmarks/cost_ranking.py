"""Ranking probe: do the model's predicted costs order candidate actions the way the real outcomes do?

    python -m benchmarks.cost_ranking --out outputs/cost_ranking [--tasks 6] [--candidates 32]

For each make-goal task (seeds 1000..) it draws the semantic planner's first-iteration
candidates (goal-image proposals, the central one first), predicts every candidate with
the model and scores the prediction with each goal cost, then executes every candidate
in the simulator from the same start and judges it against the goal. Per cost it reports
the Spearman correlation between predicted cost and the real moved-object error, and how
often the candidate it ranks first succeeds. Two references bound the model's part: the
same costs on the *real* final frames (a perfect model's ranking) and the best candidate
(any success among them). A resumed probe reads its finished tasks from OUT/candidates.jsonl.

``--vary`` says which part of the action the candidates differ in: ``both`` (the planner's
first iteration) or ``grasp`` (every target is the central one). ``--first-seed`` picks the
task set (the benchmark's 1000.., or held-out seeds).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr
from tqdm import tqdm

from benchmarks.machine import invocation, machine as describe_machine
from benchmarks.visual_mpc import goals
from collect.files import recorded_path
from collect.grasp_sampler import heap_points
from collect.hierarchy import elementary_movements
from planner.cost import COSTS, goal_cost
from planner.goals import judge, read_goal_image, run_semantic_action, start_episode
from planner.mpc import MPCConfig, VisualMPC
from planner.run import load_planning_model
from planner.semantic import SemanticPlanner, grasp_centrings, movement_batch, with_prior
from sim.env import PandaHeapEnv
from vpgo.device import PRECISIONS


VARY_MEANING = {"both": "grasp point and target, from the start (the planner's first iteration)",
                "grasp": "grasp point only, every target the central one, from the start"}
VARY = tuple(VARY_MEANING)


REAL_KEYS = ("success", "moved_object_error", "max_other_error", "real")


def read_rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.is_file() else []


def probe_task(env: PandaHeapEnv, model, goal_path: Path, goal: dict, cfg: MPCConfig, vary: str = "both",
               known: dict | None = None) -> list[dict]:
    """One row per candidate: its parameters, predicted costs per kind, real costs and verdict.

    ``known`` maps (seed, candidate) to an earlier row whose real outcome is reused (its
    parameters must be the same); other candidates are executed in the simulator."""
    if vary not in VARY:
        raise ValueError(f"--vary must be one of {VARY}, got {vary!r}")
    image = read_goal_image(goal_path, env.config.image_size)
    mpc = VisualMPC(env, model, image, cfg)
    planner = SemanticPlanner(mpc.imagination, mpc.cost, cfg.semantic, goal_image=image)
    rng = np.random.default_rng(goal["seed"])
    frames, actions = start_episode(env, goal["seed"])
    points = heap_points(env, planner.sampler)
    proposals = planner.read_goal(env, points, frames[-1])
    thetas = planner.first_thetas(env, points, proposals, rng)
    if vary == "grasp":
        thetas[:, 2:4] = thetas[0, 2:4]
    semantic = [planner.candidate(env, points, theta) for theta in thetas]
    movements = [elementary_movements(env, a) for a in semantic]
    predicted = mpc.imagination.rollouts(np.stack(frames), np.stack(actions), movement_batch(movements),
                                         env.ee_state(), grasp_centrings(env, semantic))
    predicted_costs = {kind: goal_cost(predicted, mpc.goal, kind, cfg.final_weight).numpy() for kind in COSTS}
    rows = []
    for i, action in enumerate(semantic):
        row = {"seed": goal["seed"], "candidate": i, "theta": thetas[i].tolist(),
               "predicted": {k: float(v[i]) for k, v in predicted_costs.items()}}
        earlier = (known or {}).get((goal["seed"], i))
        if earlier is not None:
            if not np.allclose(earlier["theta"], row["theta"]):
                raise ValueError(f"--real-from: seed {goal['seed']} candidate {i} has other parameters there "
                                 f"({earlier['theta']}) than here ({row['theta']}); probe the same tasks and settings")
            rows.append(row | {k: earlier[k] for k in REAL_KEYS})
            continue
        start_episode(env, goal["seed"])
        real = run_semantic_action(env, action)
        verdict = judge(env, goal)
        video = torch.from_numpy(np.stack(real)).permute(0, 3, 1, 2).float()[None, None] / 255
        rows.append(row | {"success": verdict["success"], "moved_object_error": verdict["moved_object_error"],
                           "max_other_error": verdict["max_other_error"],
                           "real": {k: float(goal_cost(video, mpc.goal, k, cfg.final_weight)) for k in COSTS}})
    return rows


def ranking_row(by_seed: dict[int, list[dict]], name: str, source: str, score) -> str:
    """One table row: ``score(candidates)`` gives each task's candidates' costs (lowest first-ranked)."""
    rho, wins, errors = [], 0, []
    for candidates in by_seed.values():
        costs = score(candidates)
        error = np.array([max(c["moved_object_error"], c["max_other_error"]) for c in candidates])
        rho.append(spearmanr(costs, error).statistic)
        first = candidates[int(np.argmin(costs))]
        wins += first["success"]
        errors.append(first["moved_object_error"] * 100)
    return f"| {name} | {source} frames | {np.nanmean(rho):+.2f} | {wins}/{len(by_seed)} | {np.median(errors):.1f} |"


def summarise(rows: list[dict], prior_weights: tuple[float, ...] = ()) -> str:
    """The table; each of ``prior_weights`` adds the predicted costs with the planner's goal-image
    prior of that weight (centred on the central proposal, scaled by the task's median cost)."""
    seeds = sorted({r["seed"] for r in rows})
    by_seed = {s: sorted((r for r in rows if r["seed"] == s), key=lambda r: r["candidate"]) for s in seeds}
    lines = [f"{len(seeds)} tasks, {len(rows) // max(1, len(seeds))} candidates each. "
             f"Any candidate succeeds on {sum(any(r['success'] for r in c) for c in by_seed.values())} tasks; "
             f"the central proposal (the no-model baseline's choice) on "
             f"{sum(c[0]['success'] for c in by_seed.values())}.", "",
             "| cost | scored on | Spearman with real moved-object error (mean over tasks) | first-ranked succeeds | "
             "first-ranked error, median (cm) |", "|---|---|---|---|---|"]

    def costs(candidates: list[dict], source: str, kind: str) -> np.ndarray:
        return np.array([c[source][kind] for c in candidates])

    def prior(candidates: list[dict], kind: str, weight: float) -> np.ndarray:
        predicted, thetas = costs(candidates, "predicted", kind), np.array([c["theta"] for c in candidates])
        return with_prior(predicted, thetas, thetas[0, :4], weight, float(np.median(predicted)))

    for source in ("predicted", "real"):
        for kind in COSTS:
            lines.append(ranking_row(by_seed, kind, source, lambda c: costs(c, source, kind)))
        for weight in prior_weights if source == "predicted" else ():
            for kind in COSTS:
                lines.append(ranking_row(by_seed, f"{kind} + prior {weight:g}", source,
                                         lambda c: prior(c, kind, weight)))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="VP-GO checkpoint (default: the shipped model)")
    parser.add_argument("--out", default="outputs/cost_ranking")
    parser.add_argument("--tasks", type=int, default=6, help="goal tasks, seeds FIRST_SEED ..")
    parser.add_argument("--first-seed", type=int, default=1000, help="the first task's seed")
    parser.add_argument("--candidates", type=int, default=32)
    parser.add_argument("--samples", type=int, default=1, help="model samples per candidate")
    parser.add_argument("--temperature", type=float, default=MPCConfig.temperature,
                        help="scale of the model's latent noise; 0 predicts the prior's mean")
    parser.add_argument("--vary", choices=VARY, default="both",
                        help="what the candidates differ in: both, or grasp (every target the central one)")
    parser.add_argument("--precision", choices=PRECISIONS[:3], default=MPCConfig.precision,
                        help="of the model's predictions")
    parser.add_argument("--real-from", type=Path, default=None,
                        help="an earlier probe's candidates.jsonl (same tasks and candidates) whose real outcomes "
                             "are reused, so only this model's predictions are computed")
    parser.add_argument("--prior-weights", default="0.5,1",
                        help="comma-separated weights of the planner's goal-image prior to rank with as well")
    args = parser.parse_args()
    if args.real_from is not None and not args.real_from.is_file():
        parser.error(f"--real-from {args.real_from}: no such file; give an earlier probe's candidates.jsonl")

    try:
        weights = tuple(float(w) for w in args.prior_weights.split(",") if w.strip())
    except ValueError:
        parser.error(f"--prior-weights {args.prior_weights!r}: expected comma-separated numbers, e.g. 0.5,1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = PandaHeapEnv()
    model, checkpoint, context = load_planning_model(args.checkpoint, MPCConfig.device, env.config.image_size)
    cfg = MPCConfig(samples=args.samples, temperature=args.temperature, precision=args.precision, context=context)
    cfg = replace(cfg, semantic=replace(cfg.semantic, candidates=args.candidates))
    seeds = list(range(args.first_seed, args.first_seed + args.tasks))
    tasks = goals(env, out, seeds)
    path = out / "candidates.jsonl"
    rows = read_rows(path)
    known = {(r["seed"], r["candidate"]): r for r in read_rows(args.real_from)} if args.real_from else None
    done = {r["seed"] for r in rows}
    with open(path, "a") as log:
        for seed in tqdm([s for s in seeds if s not in done], desc="ranking probe", unit="task"):
            for row in probe_task(env, model, *tasks[seed], cfg, args.vary, known):
                rows.append(row)
                log.write(json.dumps(row) + "\n")
            log.flush()
    env.close()
    reused = f"Real outcomes read from `{args.real_from}`. " if args.real_from else ""
    text = (f"Ranking probe, model `{recorded_path(checkpoint)}`, {describe_machine()}. "
            f"Command: `{invocation()}`\n\n{reused}Candidates vary in: {VARY_MEANING[args.vary]}.\n\n"
            f"{summarise([r for r in rows if r['seed'] in seeds], weights)}")
    print(text)
    (out / "summary.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
