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
    pictures = []  # the qualitative comparison (the paper's Fig. A5), where the evaluations kept theirs
    for name, caption in ((BASELINE, "From scratch"), ("finetune", "Pre-trained on random exploration, fine-tuned")):
        picture = args.out / name / "evaluation" / "predictions.png"
        if picture.is_file():
            shutil.copy(picture, args.out / f"predictions_{name}.png")
            pictures.append(f"{caption}:\n\n![{name}](predictions_{name}.png)")
        else:
            pictures.append(f"{caption}: no picture, its evaluation was reused without `{picture}`.")
    write(args, "A5: fine-tuning vs from scratch, per stage (average of N)",
          "\n\n".join([stage_comparison_table(models), *pictures]))
