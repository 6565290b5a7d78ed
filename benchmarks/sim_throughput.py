"""Environment throughput against raw MuJoCo stepping of the same scenes, in one run.

Prints, for a few seeds: env steps/s, rendered frames/s (RGB + depth at the
observation size), raw ``mj_step`` steps/s of the same compiled scene, the
env-over-raw-physics ratio, and the split of env step time into physics, IK,
rendering and the rest (Python). Run: ``.venv/bin/python benchmarks/sim_throughput.py``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

import sim  # noqa: F401, E402  (first: sim sets MUJOCO_GL before anything imports MuJoCo)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.machine import invocation, machine  # noqa: E402
from sim.env import PandaHeapEnv  # noqa: E402


def measure(seeds: range, steps: int) -> dict[str, float]:
    env = PandaHeapEnv()
    rng = np.random.default_rng(0)
    totals = dict(env_time=0.0, env_steps=0, raw_time=0.0, raw_steps=0, render_time=0.0, frames=0,
                  reset_time=0.0)
    split = dict(physics=0.0, ik=0.0, render=0.0)
    bound = env.action_spec().maximum
    for seed in seeds:
        start = time.perf_counter()
        env.reset(seed=seed)
        totals["reset_time"] += time.perf_counter() - start
        snapshot = mujoco.MjData(env.model)
        mujoco.mj_copyData(snapshot, env.model, env.data)

        env.timings.clear()
        start = time.perf_counter()
        for _ in range(steps):
            env.step(rng.uniform(-bound, bound))
        totals["env_time"] += time.perf_counter() - start
        totals["env_steps"] += steps
        for phase in split:
            split[phase] += env.timings[phase]

        # The same scene from the same state, physics only, no control.
        n = steps * env.config.substeps
        start = time.perf_counter()
        mujoco.mj_step(env.model, snapshot, nstep=n)
        totals["raw_time"] += time.perf_counter() - start
        totals["raw_steps"] += n

        start = time.perf_counter()
        for _ in range(steps):
            env.render()
            env.render(depth=True)
        totals["render_time"] += time.perf_counter() - start
        totals["frames"] += steps
    env.close()
    substeps = env.config.substeps
    env_rate = totals["env_steps"] / totals["env_time"]
    raw_rate = totals["raw_steps"] / totals["raw_time"]
    result = {
        "env_steps_per_s": env_rate,
        "rgbd_frames_per_s": totals["frames"] / totals["render_time"],
        "raw_mj_steps_per_s": raw_rate,
        "raw_physics_env_steps_per_s": raw_rate / substeps,
        "env_vs_raw_physics": env_rate / (raw_rate / substeps),
        "reset_s": totals["reset_time"] / len(seeds),
        "substeps": substeps,
        "timestep_ms": env.config.scene.timestep * 1000,
    }
    for phase, seconds in split.items():
        result[f"share_{phase}"] = seconds / totals["env_time"]
    result["share_python"] = 1.0 - sum(result[f"share_{p}"] for p in split)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30, help="env steps per seed (an episode)")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args()
    r = measure(range(args.seeds), args.steps)
    if args.json:
        args.json.write_text(json.dumps({**r, "machine": machine(), "command": invocation()}, indent=1))
    print(f"env steps/s            {r['env_steps_per_s']:8.2f}   "
          f"(one step = {r['substeps']} physics steps of {r['timestep_ms']:g} ms)")
    print(f"raw physics env-steps/s{r['raw_physics_env_steps_per_s']:8.2f}   "
          f"({r['raw_mj_steps_per_s']:.0f} mj_step/s, same scenes and states)")
    print(f"env / raw physics      {r['env_vs_raw_physics']:8.2f}")
    print(f"RGB-D frames/s         {r['rgbd_frames_per_s']:8.1f}   (48x64 RGB + depth)")
    print(f"reset (compile+settle) {r['reset_s']:8.2f} s")
    print("env step time split:   " + ", ".join(
        f"{p} {100 * r[f'share_{p}']:.0f}%" for p in ("physics", "ik", "render", "python")))


if __name__ == "__main__":
    main()
