"""The demo: one heuristic grasp-and-move episode, its file and its pictures.

Renders the cell, samples a grasp on the heap's point cloud, executes the semantic
action through IK, writes the episode file, a labelled contact sheet (PNG) and a
GIF, and prints where they are.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import collect  # noqa: F401  (sets MUJOCO_GL before MuJoCo renders)
from collect.episode_file import write_episode
from collect.inspect import episode_gif_frames, labelled_sheet
from collect.policies import grasp_episode
from sim.env import PandaHeapEnv
from sim.media import write_gif, write_png


def run_demo(out: Path, seed: int = 2) -> dict:
    env = PandaHeapEnv()
    episode = grasp_episode(env, seed)
    env.close()
    grasp = episode.grasps[0]
    return {
        "episode": write_episode(out / "episode_demo.hdf5", episode),
        "contact_sheet": write_png(out / "grasp_contact_sheet.png", labelled_sheet(episode)),
        "gif": write_gif(out / "grasp.gif", episode_gif_frames(episode)),
        "object": grasp.object, "lifted_m": grasp.lifted, "success": grasp.success, "frames": episode.length,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=2, help="heap and sampler seed")
    args = parser.parse_args(argv)
    r = run_demo(args.out, args.seed)
    verdict = "lifted and carried" if r["success"] else "not carried (grasp failed)"
    print(f"seed {args.seed}: {r['frames']} frames; grasped {r['object'] or 'nothing'}, {verdict}, "
          f"height gain {100 * r['lifted_m']:.1f} cm")
    print(f"episode file:  {r['episode']}")
    print(f"contact sheet: {r['contact_sheet']}")
    print(f"animation:     {r['gif']}")


if __name__ == "__main__":
    main()
