"""Foresight of whole actions: the long-horizon training options, each against the paper's
training, on the same grasp data, budget and evaluation (2 context frames, then every frame
of the shortest grasp-and-move), scored where it matters, inside the moved object's mask."""

from scripts.experiments.common import data, evaluate, parser, train, write
from vpgo.report import cell

HORIZON = 43  # frames of the shortest grasp-and-move after its 2 context frames
PAPER = {"change-weight": "0", "free-bits": "0", "own-frames": "0"}
RECIPE = {**PAPER, "change-weight": "4", "free-bits": "1"}
VARIANTS = {
    "paper's training": PAPER,
    "recipe (change-weighted L1, 1 free nat)": RECIPE,
    "recipe, plain L1": {**RECIPE, "change-weight": "0"},
    "recipe, no free bits": {**RECIPE, "free-bits": "0"},
    "recipe, scheduled sampling 0.5": {**RECIPE, "own-frames": "0.5"},
}


def flags(options: dict[str, str], steps: int | None) -> list[str]:
    whole = ["--windows", "action", "--horizon", str(HORIZON), "--precision", "auto"]
    if steps:
        whole += ["--curriculum", str(steps // 2), "--own-frames-ramp", str(steps // 2)]
    return whole + [item for name, value in options.items() for item in (f"--{name}", value)]


def row(name: str, results: dict) -> str:
    model, copy, shuffled = (results[k] for k in ("model", "copy_last_frame", "shuffled_actions"))

    def obj(variant: dict, where: str) -> str:
        entry = variant["object_psnr"]
        entry = entry["final_goal"] if where == "final goal" else entry.get("phases", {}).get(where)
        return cell(entry and entry["average"], "psnr")

    gain = model["psnr"]["best"]["mean"] - model["psnr"]["average"]["mean"]
    return (f"| {name} | {cell(model['psnr']['average'], 'psnr')} | {cell(copy['psnr']['average'], 'psnr')} | "
            f"{gain:.2f} | " + " | ".join(f"{obj(model, w)} | {obj(copy, w)} | {obj(shuffled, w)}"
                                          for w in ("moving", "final goal")) + " |")


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--steps", type=int, default=None, help="training steps per variant (default: the scale's)")
    p.add_argument("--batch-size", type=int, default=None, help="per variant (default: the scale's)")
    p.add_argument("--sequences", type=int, default=None, help="evaluated windows (default: the scale's)")
    p.add_argument("--samples", type=int, default=None, help="samples per window (default: the scale's)")
    args = p.parse_args(argv)
    grasp = data(args, "grasp")
    batch = ["--batch-size", str(args.batch_size)] if args.batch_size else []
    evaluation = ["--horizon", str(HORIZON), "--metrics", "psnr,object_psnr"] + [
        item for flag, value in (("--sequences", args.sequences), ("--samples", args.samples)) if value
        for item in (flag, str(value))]
    lines = ["| training | PSNR average | copy last frame | best - average (dB) | object PSNR moving | copy | "
             "shuffled | object PSNR final goal | copy | shuffled |", "|---" * 10 + "|"]
    for index, (name, options) in enumerate(VARIANTS.items()):
        run = f"foresight_{index}"
        checkpoint = train(args, run, grasp, flags(options, args.steps) + batch, args.steps)
        results = evaluate(args, run, checkpoint, grasp, evaluation)["results"]
        lines.append(row(name, results))
    write(args, "Foresight of whole actions: training options against the paper's",
          "Object PSNR: inside the mask of the objects that move (average of the samples, dB).\n\n"
          + "\n".join(lines))


if __name__ == "__main__":
    main()
