"""A3: with and without the robot's state (end-effector pose and opening) as input."""

from scripts.experiments.common import BASELINE, data, evaluate, parser, table, train, write

if __name__ == "__main__":
    args = parser(__doc__).parse_args()
    grasp = data(args, "grasp")
    rows = {"actions": evaluate(args, BASELINE, lambda: train(args, BASELINE, grasp), grasp),
            "actions + state": evaluate(args, "state", lambda: train(args, "state", grasp, ["--use-state"]), grasp)}
    write(args, "A3: contribution of the robot's state", table(rows))
