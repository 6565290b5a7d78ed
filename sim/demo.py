"""``sim-demo``: render the cell and run one scripted top-down grasp.

Writes a contact sheet (PNG) of the 48x64 observations, a GIF of the episode at a
larger size, and prints where they are and whether the object was lifted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sim  # noqa: F401  (sets MUJOCO_GL before MuJoCo renders)
from sim.env import PandaHeapEnv
from sim.media import contact_sheet, upscale, write_gif, write_png
from sim.scripted import closing_yaw, top_down_grasp, width_across


def run_grasp_demo(out: Path, seed: int = 0, gif_size: tuple[int, int] = (240, 320)) -> dict:
    """Grasp the highest soft object of the heap of ``seed``; returns what happened."""
    env = PandaHeapEnv()
    first = env.reset(seed=seed)
    soft = [o for o in env.object_states() if o.soft]
    target = max(soft, key=lambda o: o.position[2])
    yaw = closing_yaw(target.vertices)
    actions = top_down_grasp(env, target.position, yaw=yaw,
                             opening=width_across(target.vertices, yaw) + 0.025)
    observations, large = [first.observation["rgb"]], [env.render(*gif_size)]
    for action in actions:
        observations.append(env.step(action).observation["rgb"])
        large.append(env.render(*gif_size))
    lifted = {o.name: o.position[2] for o in env.object_states()}[target.name] - target.position[2]
    env.close()
    sheet = write_png(out / "grasp_contact_sheet.png", upscale(contact_sheet(observations), 2))
    gif = write_gif(out / "grasp.gif", large)
    return {"seed": seed, "object": target.name, "shape": target.shape, "lifted_m": float(lifted),
            "steps": len(actions), "contact_sheet": sheet, "gif": gif}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="heap seed")
    args = parser.parse_args(argv)
    result = run_grasp_demo(args.out, args.seed)
    print(f"seed {result['seed']}: grasped {result['object']} ({result['shape']}), lifted "
          f"{100 * result['lifted_m']:.1f} cm in {result['steps']} steps")
    print(f"contact sheet: {result['contact_sheet']}")
    print(f"animation:     {result['gif']}")


if __name__ == "__main__":
    main()
