"""A4: per-stage metrics (approaching, grasping, moving, average, final goal) on grasp episodes."""

from scripts.experiments.common import BASELINE, data, evaluate, parser, train, write

from vpgo.report import phase_table

if __name__ == "__main__":
    p = parser(__doc__)
    p.add_argument("--checkpoint", default=None, help="evaluate this model instead of training one")
    args = p.parse_args()
    grasp = data(args, "grasp")
    name = "a4" if args.checkpoint else BASELINE
    results = evaluate(args, name, args.checkpoint or (lambda: train(args, BASELINE, grasp)), grasp)["results"]
    measured = [m for m in ("psnr", "ssim", "object_psnr", "lpips") if m in results["model"]]
    write(args, "A4: VP-GO per semantic-action stage", phase_table(results, measured, "model"))
