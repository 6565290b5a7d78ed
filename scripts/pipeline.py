"""The paper's pipeline, one command: collect -> pre-train -> fine-tune -> evaluate -> plan.

    python -m scripts.pipeline --scale smoke|cpu|paper --out outputs/pipeline_<scale>

Every stage is the command a user would type (printed before it runs), so a cluster
user can take any stage out and run it elsewhere. Stages whose output is complete are
skipped; interrupted collection and training resume. Pre-training uses simulated
RoboNet-style random exploration (``--policy random``) unless ``--pretrain-data``
points at real RoboNet files; fine-tuning uses the grasp episodes.

Scales: ``smoke`` (minutes; the integration test runs it: 2 collection shards and a
2-process training), ``cpu`` (a few hours on 2 cores), ``paper`` (5000 episodes, the
paper config, 400k steps, torchrun over all GPUs of the node; not run in CI).
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
from pathlib import Path

from collect.runner import usable_cpus
from scripts.scales import SCALES, Scale

BIN = Path(sys.executable).parent


def stages(scale: Scale, out: Path, pretrain_data: str | None) -> list[tuple[str, list[str], Path]]:
    """(name, command, output that marks the stage complete)."""
    seed_args = ["--seed", "0"]

    def collect(policy: str, n: int) -> list[tuple[str, list[str], Path]]:
        folder = out / f"{policy}_episodes"
        return [(f"collect {policy} {k}/{scale.shards}",
                 [str(BIN / "collect-episodes"), "--n", str(n), "--policy", policy, "--out", str(folder),
                  "--shard", f"{k}/{scale.shards}", "--workers", str(min(2, usable_cpus())), "--quiet",
                  *seed_args], folder / (f"summary_shard{k}of{scale.shards}.json" if scale.shards > 1
                                          else "summary.json"))
                for k in range(scale.shards)]

    def train(name: str, data: str, steps: int, init: Path | None) -> tuple[str, list[str], Path]:
        run = out / name
        command = [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", scale.processes, str(BIN / "train-vpgo")]
        if scale.processes == "1":
            command = [str(BIN / "train-vpgo")]
        command += ["--data", data, "--out", str(run), "--config", scale.config, "--steps", str(steps),
                    "--batch-size", str(scale.batch_size), "--precision", scale.precision, *seed_args]
        if init:
            command += ["--init", str(init)]
        if (run / "checkpoint.pt").is_file():
            command.append("--resume")
        return (name, command, run / "final.pt")

    plan = [("make goal", [str(BIN / "make-goal"), "--seed", "1000", "--out", str(out / "goal" / "goal.png")],
             out / "goal" / "goal.json")]
    pretrain_source = pretrain_data or str(out / "random_episodes")
    return [
        *([] if pretrain_data else collect("random", scale.random_episodes)),
        *collect("grasp", scale.grasp_episodes),
        train("pretrain", pretrain_source, scale.pretrain_steps, None),
        train("finetune", str(out / "grasp_episodes"), scale.finetune_steps, out / "pretrain" / "final.pt"),
        ("evaluate", [str(BIN / "evaluate-vpgo"), "--checkpoint", str(out / "finetune" / "final.pt"), "--data",
                      str(out / "grasp_episodes"), "--split", "all" if scale.grasp_episodes < 100 else "test",
                      *scale.evaluation(),
                      "--out", str(out / "evaluation"), *seed_args], out / "evaluation" / "report.md"),
        *plan,
        ("plan", [str(BIN / "run-visual-mpc"), "--goal", str(out / "goal" / "goal.png"), "--checkpoint",
                  str(out / "finetune" / "final.pt"), *scale.planner, "--out", str(out / "visual_mpc")],
         out / "visual_mpc" / "result.json"),
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", choices=sorted(SCALES), default="smoke")
    parser.add_argument("--out", type=Path, default=None, help="default: outputs/pipeline_<scale>")
    parser.add_argument("--pretrain-data", default=None, help="real RoboNet files to pre-train on instead")
    parser.add_argument("--dry-run", action="store_true", help="print the commands only")
    args = parser.parse_args(argv)
    out = args.out or Path("outputs") / f"pipeline_{args.scale}"
    for name, command, done in stages(SCALES[args.scale], out, args.pretrain_data):
        if done.is_file():
            print(f"[{name}] done: {done}")
            continue
        print(f"[{name}] {shlex.join(command)}", flush=True)
        if not args.dry_run:
            env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")} \
                if Path(command[0]).name == "torchrun" else None
            subprocess.run(command, check=True, env=env)
    print(f"pipeline outputs: {out}")


if __name__ == "__main__":
    main()
