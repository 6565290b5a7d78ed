"""A4: per-stage metrics (approaching, grasping, moving, average, final goal) on grasp episodes."""

from common import BASELINE, data, evaluate, parser, train, write

if __name__ == "__main__":
    p = parser(__doc__)
    p.add_argument("--checkpoint", default=None, help="evaluate this model instead of training one")
    args = p.parse_args()
    grasp = data(args, "grasp")
    name = "a4" if args.checkpoint else BASELINE
    evaluate(args, name, args.checkpoint or train(args, BASELINE, grasp), grasp)
    report = (args.out / name / "evaluation" / "report.md").read_text()
    stages = report.split("## Per stage (VP-GO)", 1)[1].split("##")[0].strip()
    write(args, "A4: VP-GO per semantic-action stage", stages)
