"""Write the README's headline table and docs/results.md from the benchmark outputs in docs/results/
(never by hand).

    python -m benchmarks.readme_results [--check]

Reads sim_throughput.json, train_throughput.json, collect_500_grasp_summary.json,
evaluation/metrics.json (and, for the README, evaluation/test_split_5000/sequences_128/metrics.json),
visual_mpc/**/summary.json and experiments/*.md, and replaces the
text between the ``<!-- results:start -->`` and ``<!-- results:end -->`` markers of README.md
(the headline table) and docs/results.md (everything). With --check it only reports whether
both are up to date.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from vpgo.report import LABELS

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
             f"--samples {p['samples']} --sequences {p['config']['sequences']} --windows {p.get('windows', 'any')} "
             f"--horizon {p['horizon']} "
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


# The closed-loop runs the headline reports: (folder, its seeds, the model it ran). Stage 4 was
# shipped before stage 5, stage 5 before its weights with the paste; the older runs' summaries
# name only the weights' path, which they shared.
PLANNING_RUNS = (("visual_mpc", "1000-1019, the settings chosen on them", "stage 4"),
                 ("visual_mpc/heldout_2000", "2000-2039, the stop's ratio chosen on them (run at ratio 1)", "stage 4"),
                 ("visual_mpc/heldout_3000", "3000-3039, run without the stop, seen before its ratio was chosen",
                  "stage 4"),
                 ("visual_mpc/heldout_4000", "4000-4039, never used to choose", "stage 4"),
                 ("visual_mpc/heldout_5000", "5000-5039, never used to choose", "stage 4"),
                 ("visual_mpc/heldout_6000", "6000-6039, never used to choose", "stage 4"),
                 ("visual_mpc/target_opening/before_7000", "7000-7039, never used to choose", "stage 4"),
                 ("visual_mpc/heldout_7000", "7000-7039, the same with target proposals 2 px wide", "stage 4"),
                 ("visual_mpc/heldout_8000", "8000-8039, never used to choose, target proposals 2 px wide", "stage 4"),
                 ("visual_mpc/heldout_9000", "9000-9039, never used to choose, target proposals 2 px wide",
                  "stage 4"),
                 ("visual_mpc/heldout_10000", "10000-10039, never used to choose, target proposals 2 px wide",
                  "stage 4"),
                 ("visual_mpc/heldout_12000/stage4_model", "12000-12039, stage 5 was chosen to ship on them", "stage 4"),
                 ("visual_mpc/heldout_12000", "12000-12039, the same tasks", "stage 5"),
                 ("visual_mpc/heldout_13000/stage4_model", "13000-13039, never used to choose", "stage 4"),
                 ("visual_mpc/heldout_13000", "13000-13039, the same tasks", "stage 5"),
                 ("visual_mpc/heldout_14000", "14000-14039, never used to choose", "stage 5"),
                 ("visual_mpc/heldout_15000/stage5_model", "15000-15039, never used to choose", "stage 5"),
                 ("visual_mpc/heldout_15000", "15000-15039, the same tasks", "stage 5 + paste (shipped)"),
                 ("visual_mpc/heldout_16000", "16000-16039, never used to choose", "stage 5 + paste (shipped)"),
                 ("visual_mpc/heldout_18000", "18000-18039, never used to choose", "stage 5 + paste (shipped)"),
                 ("visual_mpc/heldout_19000", "19000-19039, never used to choose", "stage 5 + paste (shipped)"),
                 ("visual_mpc/heldout_20000", "20000-20039, never used to choose", "stage 5 + paste (shipped)"),
                 ("visual_mpc/empty_grasp/tune_17000", "17000-17039, the empty-grasp rule chosen on them",
                  "shipped, empty-grasp rule"),
                 ("visual_mpc/empty_grasp/report_18000", "18000-18039, the same tasks", "shipped, empty-grasp rule"),
                 ("visual_mpc/empty_grasp/report_19000", "19000-19039, the same tasks", "shipped, empty-grasp rule"),
                 ("visual_mpc/empty_grasp/report_20000", "20000-20039, the same tasks", "shipped, empty-grasp rule"),
                 ("visual_mpc/heldout_21000", "21000-21039, never used to choose", "shipped, empty-grasp rule"),
                 ("visual_mpc/heldout_22000", "22000-22039, never used to choose", "shipped, empty-grasp rule"),
                 ("visual_mpc/heldout_23000", "23000-23039, never used to choose", "shipped, empty-grasp rule"))
# The largest draw of the 5000-episode collection's test split (48-window draws differ by up to 0.8 dB).
HEADLINE_EVALUATION = "evaluation/test_split_5000/sequences_128"
HEADLINE_PLANNERS = {"semantic": "with the model", "proposals": "goal image alone, no model", "oracle": "oracle"}


def headline() -> str:
    """The README's table: planning success with and without the model, and the prediction's
    object PSNR against copy-last-frame at the final goal."""
    lines = ["| goal tasks (seeds) | " + " | ".join(HEADLINE_PLANNERS.values()) + " |", "|---" * 4 + "|"]
    for folder, seeds, model in PLANNING_RUNS:
        run = _load(f"{folder}/summary.json")
        if run is None:
            continue
        cells = []
        for planner in HEADLINE_PLANNERS:
            rows = [r for r in run["rows"] if r["planner"] == planner]
            cells.append(f"{sum(r['success'] for r in rows)}/{len(rows)}" if rows else "-")
        lines.append(f"| {seeds}; {model} | " + " | ".join(cells) + " |")
    evaluation = _load(f"{HEADLINE_EVALUATION}/metrics.json")
    if evaluation:
        p, results = evaluation["protocol"], evaluation["results"]
        lines += ["", f"Prediction at the last frame of whole actions ({p['sequences']} windows from "
                  f"{p['episodes']} {p['split']} episodes of the 5000-episode collection, average of "
                  f"{p['samples']} samples, dB; "
                  f"`docs/results/{HEADLINE_EVALUATION}/`):", "",
                  "| | whole frame | object mask | where the object arrived | where it left |", "|---|---|---|---|---|"]
        for variant in ("model", "copy_last_frame", "shuffled_actions"):
            cells = [results[variant].get(m, {}).get("final_goal", {}).get("average")
                     for m in ("psnr", "object_psnr", "arrived_psnr", "left_psnr")]
            lines.append(f"| {LABELS[variant]} | " + " | ".join(f"{c['mean']:.1f}" if c else "-" for c in cells) + " |")
    return "\n".join(lines)


def section() -> str:
    parts = []
    for name, render in (("sim_throughput.json", simulation), ("collect_500_grasp_summary.json", collection),
                         ("train_throughput.json", training), ("evaluation/metrics.json", evaluation),
                         ("visual_mpc/summary.json", visual_mpc)):
        data = _load(name)
        parts.append(render(data) if data else f"- (no `docs/results/{name}` yet)")
    return "\n".join(parts + experiments())


def replaced(path: Path, text: str) -> tuple[str, str]:
    """(the file as it is, the file with ``text`` between its markers)."""
    current = path.read_text()
    if START not in current or END not in current:
        sys.exit(f"{path.relative_to(ROOT)}: no {START} ... {END} markers")
    head, rest = current.split(START, 1)
    _, tail = rest.split(END, 1)
    return current, f"{head}{START}\n{text}\n{END}{tail}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    for path, text in ((ROOT / "README.md", headline()), (ROOT / "docs" / "results.md", section())):
        current, updated = replaced(path, text)
        if args.check and updated != current:
            sys.exit(f"{path.relative_to(ROOT)} results are out of date: run python -m benchmarks.readme_results")
        if not args.check:
            path.write_text(updated)


if __name__ == "__main__":
    main()
