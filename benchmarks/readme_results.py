"""Write the README's results section from the benchmark outputs in docs/results/ (never by hand).

    python -m benchmarks.readme_results [--check]

Reads sim_throughput.json, train_throughput.json, collect_500_grasp_summary.json,
evaluation/metrics.json, visual_mpc/summary.json and experiments/*.md, and replaces the text between
the README's ``<!-- results:start -->`` and ``<!-- results:end -->`` markers. With
--check it only reports whether the README is up to date.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
START, END = "<!-- results:start -->", "<!-- results:end -->"


def _load(name: str) -> dict | None:
    path = RESULTS / name
    return json.loads(path.read_text()) if path.is_file() else None


def simulation(r: dict) -> str:
    split = ", ".join(f"{p} {100 * r[f'share_{p}']:.0f} %" for p in ("physics", "render", "ik", "python"))
    return (f"- **Simulation** (`{r['command']}`; {r['machine']}): {r['env_steps_per_s']:.1f} env steps/s, "
            f"{r['env_vs_raw_physics']:.2f} of raw `mj_step` on the same scenes in the same run "
            f"({r['raw_mj_steps_per_s']:.0f} mj_step/s of {r['timestep_ms']:g} ms); time split {split}; "
            f"{r['rgbd_frames_per_s']:.0f} RGB-D frames/s; {r['reset_s']:.2f} s per reset.")


def collection(r: dict) -> str:
    hours = 5000 / r["episodes_per_second"] / 3600
    frames = r["frames"] / r["episodes"]
    return (f"- **Collection** (`collect-episodes --n {r['config']['n']} --workers {r['config']['workers']}`, "
            f"2-core machine): grasp success {100 * r['grasp_success_rate']:.1f} % "
            f"({r['grasp_successes']}/{r['grasp_attempts']}), {r['physics_failures']} physics failures, "
            f"{frames:.1f} frames per episode, {r['episodes_per_second']:.2f} episodes/s, so 5,000 episodes "
            f"take about {hours:.1f} h.")


def training(r: dict) -> str:
    rows = [f"`{x['config']}` {x['samples_per_s']:.1f} samples/s at batch {x['batch']} "
            f"({x['ratio']:.2f} of a plain conv stack of equal FLOPs)" for x in r["rows"]]
    return f"- **Training** (`{r['command']}`; {r['machine']}): " + "; ".join(rows) + "."


def evaluation(r: dict) -> str:
    from vpgo.report import overall_table, phase_table

    p = r["protocol"]
    metrics = [m for m in p["config"]["metrics"] if m not in p["unavailable"]]
    fvd = p["fvd"]
    data = " ".join(Path(d).name for d in p["data"])
    lines = [f"- **Evaluation** (`evaluate-vpgo --checkpoint {Path(p['checkpoint']).name} --data {data} "
             f"--samples {p['samples']} --sequences {p['config']['sequences']} --horizon {p['horizon']} "
             f"--fvd-samples {fvd['generated_per_sequence'] if fvd else '-'}`, "
             f"split {p['split']}: {p['sequences']} sequences from {p['episodes']} episodes, {p['seconds'] / 60:.0f} min "
             f"on {p['device']}). Mean ± standard error over sequences; SSIM in percent."
             + (f" FVD: {fvd['real_videos']} real vs {fvd['generated_videos']} generated clips of {fvd['frames']} "
                f"frames, {fvd['resize']}." if fvd else ""), "",
             overall_table(r["results"], metrics), ""]
    if isinstance(p["phases"], dict):
        lines += ["  Per stage (VP-GO):", "", phase_table(r["results"], metrics, "model"), ""]
    lines += [f"  LPIPS: {p['unavailable']['lpips']}" if "lpips" in p["unavailable"] else ""]
    return "\n".join(lines)


def visual_mpc(r: dict) -> str:
    text = (RESULTS / "visual_mpc" / "summary.md").read_text().strip()
    return "- **Visual MPC** (`python -m benchmarks.visual_mpc`):\n\n" + text


def experiments() -> list[str]:
    """The experiment scripts' tables (docs/results/experiments/*.md), pictures relinked."""
    parts = []
    for table in sorted((RESULTS / "experiments").glob("*.md")):
        title, body = table.read_text().strip().split("\n", 1)
        folder = table.parent.relative_to(ROOT).as_posix()
        body = re.sub(r"\]\(([^/):]+\.(?:png|gif))\)", rf"]({folder}/\1)", body.strip())
        parts.append(f"\n- **{title.lstrip('# ')}** (`{folder}/{table.name}`):\n\n{body}")
    return parts


def section() -> str:
    parts = []
    for name, render in (("sim_throughput.json", simulation), ("collect_500_grasp_summary.json", collection),
                         ("train_throughput.json", training), ("evaluation/metrics.json", evaluation),
                         ("visual_mpc/summary.json", visual_mpc)):
        data = _load(name)
        parts.append(render(data) if data else f"- (no `docs/results/{name}` yet)")
    return "\n".join(parts + experiments())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    readme = (ROOT / "README.md").read_text()
    if START not in readme or END not in readme:
        sys.exit(f"README.md: no {START} ... {END} markers")
    head, rest = readme.split(START, 1)
    _, tail = rest.split(END, 1)
    updated = f"{head}{START}\n{section()}\n{END}{tail}"
    if args.check:
        sys.exit(0 if updated == readme else "README.md results are out of date: run python -m benchmarks.readme_results")
    (ROOT / "README.md").write_text(updated)


if __name__ == "__main__":
    main()
