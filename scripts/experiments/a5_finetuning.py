"""A5: from scratch on grasp data vs pre-trained on random-exploration data (or real RoboNet
files via --random-data) and fine-tuned on grasp data, with the same fine-tuning steps."""

import shutil

from scripts.experiments.common import BASELINE, data, evaluate, parser, train, write

from vpgo.report import stage_comparison_table

if __name__ == "__main__":
    args = parser(__doc__).parse_args()
    grasp = data(args, "grasp")

    def finetuned():
        pretrained = train(args, "pretrain", lambda: data(args, "random"))
        return train(args, "finetune", grasp, ["--init", str(pretrained)])

    models = {"from scratch": evaluate(args, BASELINE, lambda: train(args, BASELINE, grasp), grasp)["results"]["model"],
              "fine-tuned": evaluate(args, "finetune", finetuned, grasp)["results"]["model"]}
    for name in (BASELINE, "finetune"):  # the qualitative comparison (the paper's Fig. A5)
        shutil.copy(args.out / name / "evaluation" / "predictions.png", args.out / f"predictions_{name}.png")
    write(args, "A5: fine-tuning vs from scratch, per stage (average of N)", stage_comparison_table(models) +
          f"\n\nFrom scratch:\n\n![scratch](predictions_{BASELINE}.png)\n\n"
          "Pre-trained on random exploration, fine-tuned:\n\n![fine-tuned](predictions_finetune.png)")
