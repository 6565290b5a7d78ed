"""A4: per-stage metrics (approaching, grasping, moving, average, final goal) on grasp episodes."""

from common import data, evaluate, parser, train, write

if __name__ == "__main__":
    p = parser(__doc__)
    p.add_argument("--checkpoint", default=None, help="evaluate this model instead of training one")
    args = p.parse_args()
    grasp = data(args, "grasp")
    checkpoint = args.checkpoint or train(args, "scratch", grasp)
    evaluate(args, "a4", checkpoint, grasp)
    report = (args.out / "a4" / "evaluation" / "report.md").read_text()
    stages = report.split("## Per stage (VP-GO)", 1)[1].split("##")[0].strip()
    write(args, "A4: VP-GO per semantic-action stage", stages)
