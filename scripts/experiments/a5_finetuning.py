"""A5: from scratch on grasp data vs pre-trained on random-exploration data (or real RoboNet
files via --random-data) and fine-tuned on grasp data, with the same fine-tuning steps."""

import shutil

from common import BASELINE, data, evaluate, parser, table, train, write

if __name__ == "__main__":
    args = parser(__doc__).parse_args()
    grasp, random = data(args, "grasp"), data(args, "random")
    scratch = train(args, BASELINE, grasp)
    pretrained = train(args, "pretrain", random)
    finetuned = train(args, "finetune", grasp, ["--init", str(pretrained)])
    rows = {"from scratch": evaluate(args, BASELINE, scratch, grasp),
            "pre-trained + fine-tuned": evaluate(args, "finetune", finetuned, grasp)}
    for name in (BASELINE, "finetune"):  # the qualitative comparison pictures, side by side
        shutil.copy(args.out / name / "evaluation" / "predictions.png", args.out / f"predictions_{name}.png")
    write(args, "A5: fine-tuning vs from scratch", table(rows) + f"\n\n![scratch](predictions_{BASELINE}.png) "
          "![fine-tuned](predictions_finetune.png)")
