"""Parallel, sharded, resumable collection of episode files into one directory.

Episode ``i`` of a run always gets the same seed (from the run's ``--seed`` and
``i``), whichever worker or shard collects it, so shards of a cluster array job
combine into exactly the dataset one machine would have written. Finished
episodes are files named ``episode_{i:06d}.hdf5``; a restarted run skips them.
SIGINT or SIGTERM stops the workers and raises :class:`CollectionStopped`; the
episodes being written then are partial files, removed when the run resumes.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from collect.episode_file import episode_counts, write_episode
from collect.grasp_sampler import SamplerConfig
from collect.policies import RandomPolicyConfig, grasp_episode, random_episode

POLICIES = ("grasp", "random")
MAX_ATTEMPTS = 3  # physics failures retried with a fresh seed before giving up on an episode


class CollectionStopped(Exception):
    """A signal stopped the collection; every episode file under its final name is complete."""


def _pooled(stream, stopped: list[str]):
    """A pool's results as they come, stopping between them once ``stopped`` names a signal: a
    signal handler that raised inside the pool's wait would break its lock (a traceback, not a
    one-line stop)."""
    while not stopped:
        try:
            yield stream.next(timeout=0.2)
        except StopIteration:
            return
        except mp.TimeoutError:
            pass
    raise CollectionStopped(stopped[0])


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, which cgroup, taskset and Slurm
    limits set), not the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity masks (macOS)
        return os.cpu_count() or 1


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which terminates them (no traceback per worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@dataclass(frozen=True)
class CollectConfig:
    n: int
    out: Path
    seed: int = 0
    workers: int = field(default_factory=usable_cpus)
    image_size: tuple[int, int] = (48, 64)
    policy: str = "grasp"
    shard: tuple[int, int] = (0, 1)  # (k, n): this run collects episodes i with i % n == k
    actions_per_episode: int = 1
    image_encoding: str = "png"


def episode_path(out: Path, index: int) -> Path:
    return Path(out) / f"episode_{index:06d}.hdf5"


def shard_indices(n: int, shard: tuple[int, int]) -> list[int]:
    k, count = shard
    return list(range(k, n, count))


def episode_seed(base_seed: int, index: int, attempt: int = 0) -> int:
    """Seed of episode ``index`` of a run: independent of workers and shards."""
    return int(np.random.SeedSequence([base_seed, index, attempt]).generate_state(1)[0])


_worker_env = None


def _collect_one(args: tuple[CollectConfig, int]) -> dict:
    """Collect and write one episode in a worker process; returns its small summary."""
    global _worker_env
    cfg, index = args
    import sim  # noqa: F401  (headless GL before MuJoCo renders)
    from sim.env import EnvConfig, PandaHeapEnv, PhysicsError

    if _worker_env is None:
        _worker_env = PandaHeapEnv(EnvConfig(image_size=cfg.image_size))
    failures = []
    for attempt in range(MAX_ATTEMPTS):
        seed = episode_seed(cfg.seed, index, attempt)
        start = time.perf_counter()
        try:
            if cfg.policy == "grasp":
                episode = grasp_episode(_worker_env, seed, cfg.actions_per_episode, SamplerConfig())
            else:
                episode = random_episode(_worker_env, seed, RandomPolicyConfig())
        except PhysicsError as error:
            failures.append(str(error))
            continue
        write_episode(episode_path(cfg.out, index), episode, cfg.image_encoding)
        return {"index": index, "seconds": time.perf_counter() - start, "failures": failures,
                "success": [g.success for g in episode.grasps]}
    return {"index": index, "seconds": 0.0, "failures": failures, "success": None}


def remove_partial_files(out: Path, indices: list[int]) -> None:
    """Delete partial files of these episodes, left by an interrupted run.

    Other shards may be writing into the same directory right now: theirs stay.
    """
    mine = {episode_path(out, i).name for i in indices}
    for partial in Path(out).glob(".episode_*.tmp"):
        if partial.name[1:].split(".hdf5")[0] + ".hdf5" in mine:
            partial.unlink()


def collect(cfg: CollectConfig, progress: bool = True) -> dict:
    """Collect the missing episodes of this shard, then summarise the shard's files."""
    if cfg.policy not in POLICIES:
        raise ValueError(f"--policy must be one of {POLICIES}, got {cfg.policy!r}")
    k, count = cfg.shard
    if not 0 <= k < count:
        raise ValueError(f"--shard must be K/N with 0 <= K < N, got {k}/{count}")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    indices = shard_indices(cfg.n, cfg.shard)
    remove_partial_files(out, indices)
    todo = [i for i in indices if not episode_path(out, i).exists()]

    start = time.perf_counter()
    results, successes, attempts = [], 0, 0
    bar = tqdm(total=len(indices), initial=len(indices) - len(todo), disable=not progress, unit="ep",
               desc=f"collect {cfg.policy}", smoothing=0.05)
    jobs = [(cfg, i) for i in todo]
    stopped: list[str] = []

    def stop(signum: int, _frame) -> None:
        if pool is None:  # collecting in this thread: stop at once
            raise CollectionStopped(signal.Signals(signum).name)
        stopped.append(signal.Signals(signum).name)

    if cfg.workers <= 1:
        stream = map(_collect_one, jobs)
        pool = None
    else:
        pool = mp.get_context("spawn").Pool(cfg.workers, initializer=_ignore_sigint)
        stream = _pooled(pool.imap_unordered(_collect_one, jobs), stopped)
    stoppable = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)} if stoppable else {}
    try:
        for result in stream:
            results.append(result)
            if result["success"] is not None:
                successes += sum(result["success"])
                attempts += len(result["success"])
            bar.update(1)
            if attempts:
                bar.set_postfix(grasp_success=f"{successes / attempts:.0%}")
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
        for s, handler in previous.items():
            signal.signal(s, handler)
    elapsed = time.perf_counter() - start
    summary = summarise(out, indices)
    summary.update({
        "config": {**asdict(cfg), "out": str(cfg.out)},
        "collected_now": len([r for r in results if r["success"] is not None]),
        "seconds": elapsed,
        "episodes_per_second": len(results) / elapsed if results and elapsed > 0 else None,
        "physics_failures": sum(len(r["failures"]) for r in results),
        "episodes_abandoned": [r["index"] for r in results if r["success"] is None],
    })
    name = "summary.json" if count == 1 else f"summary_shard{k}of{count}.json"
    (out / name).write_text(json.dumps(summary, indent=2))
    return summary


def summarise(out: Path, indices: list[int]) -> dict:
    """Counts read back from the episode files themselves (so resumed runs count whole), and how
    much of the image the grasped objects cover (their mean mask area over the episode)."""
    episodes = frames = grasps = successes = 0
    per_element: Counter[str] = Counter()
    areas: list[float] = []
    for i in indices:
        path = episode_path(out, i)
        if not path.exists():
            continue
        counts = episode_counts(path)
        frames += counts["frames"]
        if counts["grasped_object_area"] is not None:
            areas.append(counts["grasped_object_area"])
        episodes += 1
        per_element.update(counts["elements"])
        grasps += len(counts["grasp_success"])
        successes += int(counts["grasp_success"].sum())
    return {"episodes": episodes, "frames": frames, "grasp_attempts": grasps, "grasp_successes": successes,
            "grasp_success_rate": successes / grasps if grasps else None,
            "frames_per_element": dict(per_element),
            "grasped_object_area": None if not areas else {
                "median": float(np.median(areas)), "mean": float(np.mean(areas)),
                "share_under_1.5%": float(np.mean(np.array(areas) < 0.015)),
                "what": "fraction of the image the first grasp's object covers, mean over the episode's frames"}}
