"""Command lines: ``collect-episodes``, ``inspect-episodes`` and ``export-episodes`` (thin wrappers)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from collect.files import PathArgumentError, input_folder, output_folder


def parse_size(text: str) -> tuple[int, int]:
    """'48x64' -> (48, 64): height x width in pixels."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 48x64, got {text!r}") from None
    if h < 8 or w < 8 or h > 480 or w > 640:
        raise argparse.ArgumentTypeError(f"image size {text} outside 8x8..480x640")
    return h, w


def parse_shard(text: str) -> tuple[int, int]:
    """'K/N' -> (K, N) with 0 <= K < N."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected K/N such as 0/4, got {text!r}") from None
    if not 0 <= k < n:
        raise argparse.ArgumentTypeError(f"shard {text}: need 0 <= K < N")
    return k, n


def collect_main(argv: list[str] | None = None) -> None:
    from collect.episode_file import ENCODINGS
    from collect.runner import POLICIES, CollectConfig, CollectionStopped, collect

    default = CollectConfig(n=1, out=Path("."))
    parser = argparse.ArgumentParser(prog="collect-episodes",
                                     description="Collect PandaGrasp-style episodes in simulation.")
    parser.add_argument("--n", type=int, required=True, help="episodes in the whole dataset (all shards)")
    parser.add_argument("--out", type=Path, required=True, help="output directory (made if missing)")
    parser.add_argument("--workers", type=int, default=default.workers, help="processes (default: the CPUs this process may use)")
    parser.add_argument("--seed", type=int, default=default.seed, help="dataset seed; episode i's seed derives from it")
    parser.add_argument("--image-size", type=parse_size, default=default.image_size,
                        help="HxW, default {}x{}".format(*default.image_size))
    parser.add_argument("--policy", choices=POLICIES, default=default.policy)
    parser.add_argument("--shard", type=parse_shard, default=default.shard, help="K/N: collect episodes i %% N == K")
    parser.add_argument("--actions-per-episode", type=int, default=default.actions_per_episode,
                        help="semantic actions per episode")
    parser.add_argument("--image-encoding", choices=ENCODINGS, default=default.image_encoding,
                        help="png is lossless; jpeg is what RoboNet's loader reads")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.n < 1 or args.workers < 1 or args.actions_per_episode < 1:
        parser.error("--n, --workers and --actions-per-episode must be at least 1")
    try:
        output_folder("--out", args.out)
    except PathArgumentError as error:
        sys.exit(f"collect-episodes: {error}")

    try:
        summary = collect(CollectConfig(n=args.n, out=args.out, seed=args.seed, workers=args.workers,
                                        image_size=args.image_size, policy=args.policy, shard=args.shard,
                                        actions_per_episode=args.actions_per_episode,
                                        image_encoding=args.image_encoding), progress=not args.quiet)
    except CollectionStopped as stopped:
        on_disk = len(list(args.out.glob("episode_*.hdf5")))
        sys.exit(f"collect-episodes: stopped by {stopped}; {on_disk} complete episodes in {args.out}, "
                 "the same command resumes")
    rate = summary["grasp_success_rate"]
    print(f"{summary['episodes']} episodes, {summary['frames']} frames in {args.out}"
          + (f", grasp success {rate:.1%} ({summary['grasp_successes']}/{summary['grasp_attempts']})"
             if rate is not None and args.policy == "grasp" else ""))
    if summary["episodes_per_second"]:
        print(f"collected {summary['collected_now']} now at {summary['episodes_per_second']:.2f} episodes/s; "
              f"physics failures {summary['physics_failures']}, abandoned {len(summary['episodes_abandoned'])}")
    print("frames per element: " + json.dumps(summary["frames_per_element"]))


def inspect_main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="inspect-episodes",
                                     description="Dataset statistics and pictures of episodes.")
    parser.add_argument("data", type=Path, help="directory of episode files")
    parser.add_argument("--out", type=Path, default=None, help="where pictures go (default: DATA/inspect)")
    parser.add_argument("--episodes", type=int, default=4, help="episodes on the contact sheet")
    args = parser.parse_args(argv)

    from collect.inspect import inspect_dataset

    try:
        input_folder("DATA", args.data, "episode files (.hdf5)")
        out = output_folder("--out", args.out or args.data / "inspect")
        report = inspect_dataset(args.data, out, args.episodes)
    except (FileNotFoundError, ValueError) as error:
        sys.exit(f"inspect-episodes: {error}")
    print(report["text"])
    print(f"contact sheet: {report['contact_sheet']}")
    print(f"animation:     {report['gif']}")


def export_main(argv: list[str] | None = None) -> None:
    from collect.lerobot_export import VIDEO_CODECS

    parser = argparse.ArgumentParser(prog="export-episodes", description="Write our episodes in another format.")
    parser.add_argument("--format", choices=("lerobot",), required=True, help="lerobot: a LeRobotDataset v3.0 folder")
    parser.add_argument("--data", type=Path, required=True, help="directory of our episode files (.hdf5)")
    parser.add_argument("--out", type=Path, required=True, help="folder to write (replaced when complete)")
    parser.add_argument("--video-codec", choices=tuple(VIDEO_CODECS), default="h264-lossless",
                        help="h264-lossless reads back bit-exact; av1 is LeRobot's default and lossy")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    from collect.dataset import find_episode_files
    from collect.episode_file import EpisodeFileError
    from collect.lerobot_export import export_lerobot

    try:
        input_folder("--data", args.data, "episode files (.hdf5)")
        output_folder("--out", args.out)
        info = export_lerobot(find_episode_files([args.data]), args.out, args.video_codec, progress=not args.quiet)
    except (EpisodeFileError, PathArgumentError, ValueError) as error:
        sys.exit(f"export-episodes: {error}")
    print(f"{info['total_episodes']} episodes, {info['total_frames']} frames written to {args.out} "
          f"(LeRobotDataset {info['codebase_version']})")
