"""Command line: ``run-visual-mpc`` and ``make-goal`` (thin wrappers around :mod:`planner.run`, :mod:`planner.goals`)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from collect.files import PathArgumentError, input_file, output_file, output_folder
from planner.cost import COSTS
from planner.goals import SUCCESS_RADIUS, GoalError
from planner.mpc import PLANNERS, MPCConfig
from planner.predictor import ModelMismatch
from planner.semantic import PROPOSALS
from vpgo.device import PRECISIONS


def add_planning_flags(parser: argparse.ArgumentParser) -> None:
    """The planner settings that every planning command takes (run-visual-mpc, benchmarks.visual_mpc)."""
    parser.add_argument("--max-steps", type=int, default=MPCConfig.max_steps, help="environment steps")
    parser.add_argument("--cost", choices=COSTS, default=MPCConfig.cost, help="the planners' goal cost")
    parser.add_argument("--temperature", type=float, default=MPCConfig.temperature,
                        help="scale of the model's latent noise; 0 predicts the prior's mean")
    parser.add_argument("--prior-weight", type=float, default=MPCConfig().semantic.prior_weight,
                        help="semantic: cost per (10 cm)^2 from the goal image's central proposal, in median "
                             "costs; 0 ranks by the model alone")
    parser.add_argument("--predicted-gain-ratio", type=float, default=MPCConfig.predicted_gain_ratio,
                        help="semantic: after the first action, act only when the best plan's predicted cost is "
                             "below this times the current frame's observed cost (inf: never stop on it)")
    parser.add_argument("--precision", choices=PRECISIONS[:3], default=MPCConfig.precision,
                        help="of the model's predictions: auto (bf16 where the hardware computes in it, else "
                             "fp32), fp32 or bf16")


def planning_config(args: argparse.Namespace, **values) -> MPCConfig:
    """The MPCConfig of :func:`add_planning_flags`' parsed flags, with ``values`` (other fields)."""
    cfg = MPCConfig(max_steps=args.max_steps, cost=args.cost, temperature=args.temperature,
                    predicted_gain_ratio=args.predicted_gain_ratio, precision=args.precision, **values)
    return replace(cfg, semantic=replace(cfg.semantic, prior_weight=args.prior_weight))


def run_visual_mpc_main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="run-visual-mpc", description="Visual MPC with VP-GO towards a goal image.")
    parser.add_argument("--goal", required=True, help="goal image (PNG, RGB); a goal.json beside it enables success")
    parser.add_argument("--checkpoint", default=None, help="VP-GO checkpoint (default: the shipped small model)")
    parser.add_argument("--planner", choices=PLANNERS, default="semantic")
    parser.add_argument("--seed", type=int, default=None, help="scene seed (default: the goal.json's, else 0)")
    add_planning_flags(parser)
    parser.add_argument("--samples", type=int, default=None,
                        help="candidates per iteration (cem/icem samples, semantic candidates)")
    parser.add_argument("--iterations", type=int, default=None, help="optimiser iterations per replanning")
    parser.add_argument("--model-samples", type=int, default=MPCConfig.samples,
                        help="model samples averaged per candidate")
    parser.add_argument("--proposals", choices=PROPOSALS, default=MPCConfig().semantic.proposals,
                        help="semantic: first-iteration grasp points and targets read from the goal image, "
                             "or uniform")
    parser.add_argument("--radius", type=float, default=SUCCESS_RADIUS, help="success radius (m)")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default=MPCConfig.device)
    parser.add_argument("--out", required=True, help="output directory")
    args = parser.parse_args(argv)
    if args.max_steps < 1 or (args.samples is not None and args.samples < 2) or args.prior_weight < 0:
        parser.error("--max-steps must be at least 1, --samples at least 2 and --prior-weight at least 0")

    from planner.run import run_visual_mpc
    from vpgo.checkpoint import CheckpointError

    cfg = planning_config(args, planner=args.planner, samples=args.model_samples, device=args.device)
    changes = {k: v for k, v in (("samples", args.samples), ("iterations", args.iterations)) if v is not None}
    semantic = {("candidates" if k == "samples" else k): v for k, v in changes.items()}
    cfg = replace(cfg, cem=replace(cfg.cem, **changes), icem=replace(cfg.icem, **changes),
                  semantic=replace(cfg.semantic, **semantic, proposals=args.proposals))
    try:
        input_file("--goal", args.goal, "an RGB goal image (PNG)")
        if args.checkpoint:
            input_file("--checkpoint", args.checkpoint, "a VP-GO checkpoint (.pt)")
        output_folder("--out", args.out)
        result = run_visual_mpc(args.goal, args.out, cfg, args.checkpoint, args.seed, args.radius)
    except (GoalError, CheckpointError, ModelMismatch, ValueError) as error:
        sys.exit(f"run-visual-mpc: {error}")
    verdict = {None: "not judged (no goal.json for this seed)", True: "SUCCESS", False: "failure"}[result["success"]]
    detail = result["success_detail"]
    if detail:
        verdict += f" (moved object {detail['moved_object_error'] * 100:.1f} cm from its goal position)"
    print(f"{result['planner']}: {result['steps']} steps, cost {result['initial_cost']:.4f} -> "
          f"{result['final_cost']:.4f}; {verdict}")
    print(f"video: {result['outputs']['video']}\nresult: {result['outputs']['result']}")


def make_goal_main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="make-goal", description="A goal image from a scripted grasp-and-move.")
    parser.add_argument("--seed", type=int, required=True, help="scene seed")
    parser.add_argument("--out", required=True, help="goal image path (PNG); goal.json is written beside it")
    args = parser.parse_args(argv)

    from planner.goals import GoalError, make_goal
    from sim.env import PandaHeapEnv

    try:
        output_file("--out", args.out)
    except PathArgumentError as error:
        sys.exit(f"make-goal: {error}")
    env = PandaHeapEnv()
    try:
        goal = make_goal(env, args.seed, args.out)
    except GoalError as error:
        sys.exit(f"make-goal: {error}")
    finally:
        env.close()
    print(f"goal: {args.out} ({goal['moved_object']} moved {goal['displacement'] * 100:.1f} cm); "
          f"truth in {args.out.rsplit('/', 1)[0] + '/' if '/' in args.out else ''}goal.json")
