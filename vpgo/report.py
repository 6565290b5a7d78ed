"""What ``evaluate-vpgo`` writes: metrics.json, report.md (the paper's tables), PNG plots and a GIF."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from collect.files import atomic_write
from sim.media import contact_sheet, upscale, write_gif, write_png

LABELS = {"model": "VP-GO", "shuffled_actions": "VP-GO, shuffled actions", "copy_last_frame": "copy last frame"}
TITLES = {"psnr": "PSNR (dB)", "ssim": "SSIM", "lpips": "LPIPS", "object_psnr": "object PSNR (dB)",
          "arrived_psnr": "arrived PSNR (dB)", "left_psnr": "left PSNR (dB)", "fvd": "FVD"}
OUTLINE = (255, 230, 0)  # the moved objects' mask, drawn on the pictures


def cell(entry: dict | None, metric: str) -> str:
    if entry is None:
        return "-"
    scale, digits = (100.0, 1) if metric == "ssim" else (1.0, 3 if metric == "lpips" else 1)
    if entry.get("n", 2) < 2:  # a single value has no standard error
        return f"{entry['mean'] * scale:.{digits}f}"
    return f"{entry['mean'] * scale:.{digits}f} ± {entry['se'] * scale:.{digits}f}"


def overall_table(results: dict, metrics: list[str]) -> str:
    frame = [m for m in metrics if m != "fvd"]
    head = "| | " + " | ".join(f"{TITLES[m]} best | {TITLES[m]} average" for m in frame)
    head += " | FVD |" if "fvd" in metrics else " |"
    rule = "|---" * (1 + 2 * len(frame) + ("fvd" in metrics)) + "|"
    rows = [head, rule]
    for variant, label in LABELS.items():
        entry = results[variant]
        cells = [f"{cell(entry[m]['best'], m)} | {cell(entry[m]['average'], m)}" for m in frame]
        if "fvd" in metrics:
            cells.append(cell(entry["fvd"], "fvd"))
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


STAGES = ("approaching", "grasping", "moving", "average", "final goal")


def stage_entry(entry: dict, metric: str, stage: str) -> dict | None:
    """One metric's {best, average} over a stage's frames, all frames ("average") or the last ("final goal")."""
    found = entry.get(metric)
    if found is None:
        return None
    if stage == "average":
        return found
    return found.get("final_goal") if stage == "final goal" else found.get("phases", {}).get(stage)


def phase_table(results: dict, metrics: list[str], variant: str) -> str:
    """Table A4/5's layout: stages as rows, best and average of N per metric."""
    frame = [m for m in metrics if m != "fvd"]
    rows = ["| stage | " + " | ".join(f"{TITLES[m]} best | {TITLES[m]} average" for m in frame) + " |",
            "|---" * (1 + 2 * len(frame)) + "|"]
    for stage in STAGES:
        cells = []
        for m in frame:
            found = stage_entry(results[variant], m, stage)
            cells.append(f"{cell(found['best'], m)} | {cell(found['average'], m)}" if found else "- | -")
        rows.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def stage_comparison_table(models: dict[str, dict], metrics: tuple[str, ...] = tuple(TITLES)) -> str:
    """Table A4/5 itself: stages as rows, the models side by side per metric, average of N scores;
    FVD is one number per model, over whole clips, so it sits in the "average" row."""
    rows = ["| stage | " + " | ".join(f"{TITLES[m]} {name}" for m in metrics for name in models) + " |",
            "|---" * (1 + len(metrics) * len(models)) + "|"]
    for stage in STAGES:
        cells = []
        for m in metrics:
            for entry in models.values():
                if m == "fvd":
                    cells.append(cell(entry.get("fvd"), m) if stage == "average" else "")
                else:
                    found = stage_entry(entry, m, stage)
                    cells.append(cell(found and found["average"], m))
        rows.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _plots(out: Path, results: dict, metrics: list[str]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for metric in [m for m in metrics if m != "fvd"]:
        fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
        for variant, label in LABELS.items():
            curves = results[variant][metric]["per_frame"]
            ahead = np.arange(1, len(curves["best"]) + 1)
            line, = ax.plot(ahead, curves["average"], label=f"{label}, average", marker=".")
            if variant != "copy_last_frame":
                ax.plot(ahead, curves["best"], label=f"{label}, best of N", linestyle="--", color=line.get_color())
        ax.set_xlabel("frames ahead")
        ax.set_ylabel(TITLES[metric])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"{metric}_vs_horizon.png"
        with atomic_write(out / name) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        names.append(name)
    return names


def _to_uint8(frames) -> np.ndarray:
    return (frames.clamp(0, 1).permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)


def outline(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """frames (T, H, W, 3) uint8 with the border pixels of masks (T, H, W) drawn in ``OUTLINE``."""
    padded = np.pad(masks, ((0, 0), (1, 1), (1, 1)))
    inner = padded[:, :-2, 1:-1] & padded[:, 2:, 1:-1] & padded[:, 1:-1, :-2] & padded[:, 1:-1, 2:]
    drawn = frames.copy()
    drawn[masks & ~inner] = OUTLINE
    return drawn


def _grid(out: Path, grid: list[dict], best: list[int] | None, context: int) -> list[str]:
    """Rows per sequence: ground truth, best-PSNR sample, a random sample (sample 0); the moved
    objects' true mask outlined on all three where the episodes have segmentation."""
    if not grid:
        return []
    rows, gif = [], []
    for seq in grid:
        truth = _to_uint8(seq["truth"])
        pad = truth[:context]
        chosen = best[seq["index"]] if best is not None else 0
        for frames in (truth, np.concatenate([pad, _to_uint8(seq["samples"][chosen])]),
                       np.concatenate([pad, _to_uint8(seq["samples"][0])])):
            mask = seq.get("object_mask")
            rows.append(frames if mask is None else outline(frames, mask.numpy()))
    width = len(rows[0])
    write_png(out / "predictions.png", upscale(contact_sheet([f for r in rows for f in r], columns=width), 2))
    for t in range(width):
        gif.append(upscale(contact_sheet([r[t] for r in rows], columns=3), 2))
    write_gif(out / "predictions.gif", gif, fps=4)
    return ["predictions.png", "predictions.gif"]


def write_report(out: Path, report: dict, grid: list[dict]) -> None:
    protocol, results = report["protocol"], report["results"]
    metrics = [m for m in protocol["config"]["metrics"] if m not in protocol["unavailable"]]
    pictures = _plots(out, results, metrics)
    best = results["model"]["psnr"]["best_sample_index"] if "psnr" in metrics else None
    pictures += _grid(out, grid, best, protocol["context"])
    lines = [f"# VP-GO evaluation: `{protocol['checkpoint']}`", "",
             f"{protocol['sequences']} sequences ({protocol['episodes']} episodes, split `{protocol['split']}`) x "
             f"{protocol['samples']} samples, {protocol['context']} context frames, {protocol['horizon']} predicted; "
             f"mean ± standard error over sequences. Best: the sample with the best time-averaged score per "
             f"sequence and metric; average: the mean over the samples. SSIM in percent.", "",
             overall_table(results, metrics), ""]
    if protocol["fvd"]:
        f = protocol["fvd"]
        lines += [f"FVD: {f['real_videos']} real vs {f['generated_per_sequence']} x {f['real_videos']} generated "
                  f"clips of {f['frames']} frames, one distance per sample index over batches of {f['batch']} "
                  f"(mean ± se over those); {f['network']}, weights `{f['weights']}`, resize {f['resize']}.", ""]
    for name, message in protocol["unavailable"].items():
        lines += [f"{name.upper()} not reported: {message}", ""]
    if isinstance(protocol["phases"], dict):
        for variant in ("model", "copy_last_frame"):
            lines += [f"## Per stage ({LABELS[variant]})", "", phase_table(results, metrics, variant), ""]
    if "object_psnr" in metrics:
        lines += ["Object PSNR: inside the mask of the objects that move in the window (where each is in a frame, "
                  "together with where it was at the last context frame; outlined in yellow in the pictures). "
                  "Arrived PSNR: inside where they are in the frame only; left PSNR: where they were at the last "
                  "context frame and are not in the frame.", ""]
    lines += [f"Evaluation took {protocol['seconds']:.0f} s on {protocol['device']}.", ""]
    lines += [f"![{p}]({p})" for p in pictures if p.endswith(".png")]
    with atomic_write(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(report, indent=1))
    with atomic_write(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
