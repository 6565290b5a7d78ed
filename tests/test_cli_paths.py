"""Every command's path flags: the wrong kind of path gets one line naming the flag, the path
and what was expected, a non-zero exit, and nothing written."""

import os

import pytest

from collect.cli import collect_main, export_main, inspect_main
from planner.cli import make_goal_main, run_visual_mpc_main
from vpgo.cli import evaluate_main, train_main


@pytest.fixture
def places(tmp_path):
    file = tmp_path / "a_file.txt"
    file.write_text("keep me")
    folder = tmp_path / "a_folder"
    folder.mkdir()
    return {"file": file, "folder": folder, "missing": tmp_path / "missing", "under_file": file / "sub"}


def refused(main, argv, *expected):
    with pytest.raises(SystemExit) as stop:
        main([str(a) for a in argv])
    message = str(stop.value.code)
    assert stop.value.code not in (0, None) and "\n" not in message and "Traceback" not in message
    for part in expected:
        assert part in message, message
    return message


CASES = [
    ("collect --out file", collect_main, lambda p: ["--n", 1, "--out", p["file"]],
     ["collect-episodes: --out", "exists and is not a folder"]),
    ("collect --out under a file", collect_main, lambda p: ["--n", 1, "--out", p["under_file"]],
     ["--out", "a_file.txt is a file, so a folder cannot be made there"]),
    ("inspect DATA file", inspect_main, lambda p: [p["file"]], ["DATA", "is a file; expected a folder of episode"]),
    ("inspect DATA missing", inspect_main, lambda p: [p["missing"]], ["DATA", "no such folder"]),
    ("inspect --out file", inspect_main, lambda p: [p["folder"], "--out", p["file"]], ["--out", "not a folder"]),
    ("export --data file", export_main, lambda p: ["--format", "lerobot", "--data", p["file"], "--out", p["missing"]],
     ["export-episodes: --data", "is a file; expected a folder of episode files"]),
    ("export --out file", export_main, lambda p: ["--format", "lerobot", "--data", p["folder"], "--out", p["file"]],
     ["--out", "exists and is not a folder"]),
    ("export --out in use", export_main, lambda p: ["--format", "lerobot", "--data", p["folder"], "--out",
                                                    p["file"].parent], ["--out", "exists and is not empty"]),
    ("train --data missing", train_main, lambda p: ["--data", p["missing"], "--out", p["folder"] / "run"],
     ["train-vpgo: --data", "no such file or folder"]),
    ("train --out file", train_main, lambda p: ["--data", p["folder"], "--out", p["file"]],
     ["--out", "exists and is not a folder"]),
    ("train --init folder", train_main, lambda p: ["--data", p["folder"], "--out", p["missing"], "--init",
                                                   p["folder"]], ["--init", "is a folder; expected a VP-GO checkpoint"]),
    ("evaluate --checkpoint folder", evaluate_main, lambda p: ["--checkpoint", p["folder"], "--data", p["folder"],
                                                               "--out", p["missing"]],
     ["evaluate-vpgo: --checkpoint", "is a folder; expected a VP-GO checkpoint"]),
    ("evaluate --checkpoint missing", evaluate_main, lambda p: ["--checkpoint", p["missing"], "--data", p["folder"],
                                                                "--out", p["missing"]], ["--checkpoint", "no such file"]),
    ("evaluate --out file", evaluate_main, lambda p: ["--data", p["folder"], "--out", p["file"]],
     ["--out", "exists and is not a folder"]),
    ("evaluate --i3d-weights folder", evaluate_main, lambda p: ["--data", p["folder"], "--out", p["missing"],
                                                                "--i3d-weights", p["folder"]],
     ["--i3d-weights", "is a folder"]),
    ("mpc --goal folder", run_visual_mpc_main, lambda p: ["--goal", p["folder"], "--out", p["missing"]],
     ["run-visual-mpc: --goal", "is a folder; expected an RGB goal image"]),
    ("mpc --out file", run_visual_mpc_main, lambda p: ["--goal", p["file"], "--out", p["file"]],
     ["--out", "exists and is not a folder"]),
    ("mpc --checkpoint missing", run_visual_mpc_main, lambda p: ["--goal", p["file"], "--checkpoint", p["missing"],
                                                                 "--out", p["missing"]], ["--checkpoint", "no such file"]),
    ("make-goal --out folder", make_goal_main, lambda p: ["--seed", 0, "--out", p["folder"]],
     ["make-goal: --out", "is a folder; expected a file path"]),
    ("make-goal --out under a file", make_goal_main, lambda p: ["--seed", 0, "--out", p["under_file"] / "goal.png"],
     ["--out", "is a file, so a file cannot be made there"]),
]


@pytest.mark.parametrize("name, main, argv, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_path_flags_get_one_line_and_change_nothing(name, main, argv, expected, places):
    before = sorted(p.name for p in places["file"].parent.rglob("*"))
    refused(main, argv(places), *expected)
    assert places["file"].read_text() == "keep me"
    assert sorted(p.name for p in places["file"].parent.rglob("*")) == before


@pytest.mark.skipif(os.access("/proc/sys", os.W_OK), reason="needs a folder this user cannot write")
def test_an_unwritable_output_folder_is_refused():
    refused(collect_main, ["--n", 1, "--out", "/proc/sys/vpgo-episodes"], "--out", "cannot be written")


@pytest.mark.slow
def test_missing_parents_of_an_output_folder_are_made(tmp_path):
    out = tmp_path / "new" / "nested" / "episodes"
    collect_main(["--n", "1", "--out", str(out), "--workers", "1", "--quiet"])
    assert len(list(out.glob("episode_*.hdf5"))) == 1
