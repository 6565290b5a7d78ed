import json
import shutil
import sys
from pathlib import Path

import h5py
import pytest

from collect.dataset import find_episode_files
from scripts import pipeline
from vpgo.checkpoint import load_checkpoint, model_from_checkpoint


@pytest.mark.slow
def test_smoke_pipeline_end_to_end(tmp_path, capsys):
    out = tmp_path / "smoke"
    pipeline.main(["--scale", "smoke", "--out", str(out)])
    # Two collection shards combine into one dataset of distinct episodes per policy.
    for policy in ("random", "grasp"):
        folder = out / f"{policy}_episodes"
        shards = [json.loads((folder / f"summary_shard{k}of2.json").read_text()) for k in range(2)]
        assert [s["episodes"] for s in shards] == [3, 3]
        files = find_episode_files([folder])
        assert len(files) == 6
        with h5py.File(files[0]) as f:
            assert f["policy/actions"].shape[1] == 5
    # The 2-process trainings ran to the end, the second from the first's weights.
    pre, fine = load_checkpoint(out / "pretrain" / "final.pt"), load_checkpoint(out / "finetune" / "final.pt")
    assert pre["step"] == fine["step"] == 4 and fine["train_config"]["init"].endswith("pretrain/final.pt")
    assert len(pre["rng"]) == len(fine["rng"]) == 2  # one RNG state per process
    model_from_checkpoint(out / "finetune" / "final.pt")
    metrics = json.loads((out / "evaluation" / "metrics.json").read_text())
    assert metrics["protocol"]["sequences"] == 3 and "fvd" in metrics["results"]["model"]
    assert (out / "evaluation" / "report.md").read_text().startswith("# VP-GO evaluation")
    result = json.loads((out / "visual_mpc" / "result.json").read_text())
    assert result["steps"] == 1 and result["success"] is False
    assert (out / "visual_mpc" / "video.gif").stat().st_size > 0
    # A second run finds every stage complete and redoes nothing.
    capsys.readouterr()
    pipeline.main(["--scale", "smoke", "--out", str(out)])
    lines = capsys.readouterr().out.splitlines()
    assert all(line.startswith("[") and " done: " in line for line in lines[:-1]), lines


@pytest.fixture(scope="module")
def smoke_grasp_data(tmp_path_factory) -> str:
    """The smoke scale's grasp episodes, collected once for the experiment tests (``--grasp-data``)."""
    from collect.runner import CollectConfig, collect
    from scripts.scales import SCALES

    out = tmp_path_factory.mktemp("smoke_grasp")
    collect(CollectConfig(n=SCALES["smoke"].grasp_episodes, out=out, seed=0), progress=False)
    return str(out)


@pytest.mark.slow
def test_experiments_write_their_tables_and_share_the_baseline_at_smoke_scale(tmp_path, smoke_grasp_data):
    import subprocess

    root = Path(__file__).resolve().parents[1]

    def experiment(name: str) -> str:
        return subprocess.run([sys.executable, "-m", f"scripts.experiments.{name}", "--scale", "smoke", "--out",
                               str(tmp_path), "--grasp-data", smoke_grasp_data], check=True, capture_output=True,
                              text=True, cwd=root).stdout

    experiment("a5_finetuning")
    table = (tmp_path / "a5_finetuning.md").read_text()
    assert "PSNR (dB) from scratch | PSNR (dB) fine-tuned" in table
    assert "object PSNR (dB) from scratch | object PSNR (dB) fine-tuned" in table
    assert "python -m scripts.experiments.a5_finetuning" in table
    assert all(f"| {stage} | " in table for stage in ("approaching", "grasping", "moving", "average", "final goal"))
    assert (tmp_path / "predictions_scratch.png").is_file() and (tmp_path / "predictions_finetune.png").is_file()
    assert load_checkpoint(tmp_path / "finetune" / "final.pt")["train_config"]["init"].endswith("pretrain/final.pt")
    # A4 in the same folder reuses A5's from-scratch model and its evaluation: nothing runs again.
    log = experiment("a4_phases")
    assert "train-vpgo" not in log and "evaluate-vpgo" not in log and "| final goal |" in log
    assert "object PSNR (dB) best" in log
    assert (tmp_path / "a4_phases.md").is_file()
    # Evaluations alone (what docs/results/experiments/runs/ keeps) rebuild the table: no model, no random data.
    for model in tmp_path.glob("*/*.pt"):
        model.unlink()
    shutil.rmtree(tmp_path / "data" / "random")
    (tmp_path / "scratch" / "evaluation" / "predictions.png").unlink()  # an evaluation kept without its picture
    log = experiment("a5_finetuning")
    assert "train-vpgo" not in log and "collect-episodes" not in log and "| final goal |" in log
    assert "From scratch: no picture" in log and "![finetune](predictions_finetune.png)" in log


@pytest.mark.slow
def test_a_finished_experiment_model_is_reused_without_collecting_its_data(tmp_path):
    from scripts.experiments.common import parser, train

    args = parser("").parse_args(["--out", str(tmp_path)])
    final = tmp_path / "pretrain" / "final.pt"  # e.g. a committed model copied back (runs/README.md)
    final.parent.mkdir()
    final.touch()

    def collect_random_data() -> str:
        raise AssertionError("collected data for a model that is already trained")

    assert train(args, "pretrain", collect_random_data) == final


def test_each_foresight_option_reaches_the_training_config():
    from scripts.experiments.foresight import HORIZON, VARIANTS, flags
    from vpgo.cli import train_config

    for options in VARIANTS.values():
        cfg = train_config(["--data", "d", "--out", "o", *flags(options, 100)])
        assert (cfg.windows, cfg.horizon, cfg.curriculum) == ("action", HORIZON, 50)
        assert (cfg.change_weight, cfg.free_bits, cfg.own_frames) == tuple(
            float(options[k]) for k in ("change-weight", "free-bits", "own-frames"))


@pytest.mark.slow
def test_the_foresight_experiment_trains_and_scores_its_options_for_whole_actions(tmp_path, monkeypatch,
                                                                                    smoke_grasp_data):
    from scripts.experiments import foresight

    # One variant end to end (change-weighted L1, free bits: neither the paper's); the test above
    # covers the flags of the rest.
    variants = dict(list(foresight.VARIANTS.items())[1:2])
    monkeypatch.setattr(foresight, "VARIANTS", variants)
    monkeypatch.setattr(sys, "argv", [foresight.__file__])  # names the table
    foresight.main(["--scale", "smoke", "--out", str(tmp_path), "--grasp-data", smoke_grasp_data])
    table = (tmp_path / "foresight.md").read_text()
    assert all(f"| {name} | " in table for name in variants)
    for index, options in enumerate(variants.values()):
        saved = load_checkpoint(tmp_path / f"foresight_{index}" / "final.pt")
        assert saved["train_config"]["horizon"] == foresight.HORIZON
        metrics = json.loads((tmp_path / f"foresight_{index}" / "evaluation" / "metrics.json").read_text())
        assert metrics["protocol"]["horizon"] == foresight.HORIZON and "object_psnr" in metrics["results"]["model"]
