"""The Table 1/2 runner end to end at its smoke scale: one cell through the real collector,
lerobot-train and lerobot-eval, a resumed run that skips it, and the generated report."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.datasets import LeRobotDataset, resolve_delta_timestamps
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

import lerobot_policy_codig  # noqa: F401  (registers the policy types)
from lerobot_codig import bench
from lerobot_codig.bench_report import fisher_exact_p


def write_cells(results, task: str, rates: dict[str, dict[int, float]], **fields) -> None:
    """Cell files as the runner writes them, with only what the report reads: a success rate per
    (row, training seed) over 50 episodes, and ``fields`` added to each."""
    machine = {"cpu": "test cpu", "cores": 2, "torch": torch.__version__, "python": "3", "cuda": None}
    for row, by_seed in rates.items():
        for seed, rate in by_seed.items():
            cell = {"task": task, "row": row, "train_seed": seed, "success_rate": rate, "episodes": 50}
            cell |= {"git_commit": "0123456789abcdef", "machine": machine, "scale": {"name": "test"}}
            bench.write_json_atomically(bench.cell_file(results, task, row, seed), cell | fields)


def smoke_cell_arguments(row: str, work: Path, results: Path) -> list[str]:
    return [
        "run",
        "--scale=smoke",
        "--tasks=box-close-v3",
        f"--rows={row}",
        f"--work={work}",
        f"--results={results}",
        "--stop-on-error",
    ]


@pytest.fixture(scope="module")
def smoke_work(tmp_path_factory) -> tuple[Path, Path]:
    """The module's work folder after the MM smoke cell made its motion demos and prior there, with
    that first run's results folder. The CoDiG smoke cell reuses both, as a sweep's cells do, so
    they are collected and trained once per module."""
    work, results = tmp_path_factory.mktemp("bench_work"), tmp_path_factory.mktemp("bench_first_results")
    assert bench.main(smoke_cell_arguments("mm", work, results)) == 0
    return work, results


@pytest.mark.slow
def test_one_cell_then_resume_then_report(smoke_work, tmp_path, capsys):
    work, first_results = smoke_work
    shutil.copytree(first_results, tmp_path / "results")
    arguments = smoke_cell_arguments("mm", work, tmp_path / "results")
    cell = json.loads((tmp_path / "results/cells/box-close-v3__mm__seed1.json").read_text())
    assert cell["row"] == "mm" and cell["policy_type"] == "codig_motion" and cell["motion_demos"] == 50
    assert cell["episodes"] == 2 and 0 <= cell["success_rate"] <= 100
    assert cell["eval_seeds"] == [1000, 1001]  # held out: demonstrations use seeds 0..999
    (evaluate,) = [command for command in cell["commands"] if command.split()[0].endswith("lerobot-eval")]
    assert "--eval.use_async_envs=false" in evaluate.split()  # smoke: no env worker processes to start
    assert len(cell["git_commit"]) >= 7 and cell["machine"]["cores"] >= 1
    trained = cell["training_losses"]["trained"]  # smoke: 4 steps, a loss logged every step
    assert trained["steps"] == 4 and trained["log_every_steps"] == 1 and len(trained["losses"]) == 4
    assert all(loss > 0 for loss in trained["losses"]) and "prior" not in cell["training_losses"]

    # A cell file from before cells recorded their losses gets them back from the training log.
    cell_path = tmp_path / "results/cells/box-close-v3__mm__seed1.json"
    recorded = cell.pop("training_losses")
    cell_path.write_text(json.dumps(cell))
    losses_command = [
        "losses",
        "--scale=smoke",
        f"--work={work}",
        f"--results={tmp_path / 'results'}",
    ]
    assert bench.main(losses_command) == 0
    backfilled = json.loads(cell_path.read_text())
    assert backfilled["training_losses"] == recorded
    added_by = backfilled["training_losses_added_by"]
    assert added_by["command"].startswith("python -m lerobot_codig.bench losses")
    # Taken before the command wrote any cell file, so its own writes do not mark the tree modified.
    assert added_by["git_commit"] == bench.git_commit()

    capsys.readouterr()
    assert bench.main(arguments) == 0
    assert "1/1 cells done; running 0" in capsys.readouterr().out

    report = tmp_path / "RESULTS.md"
    assert bench.main(["report", f"--results={tmp_path / 'results'}", f"--output={report}"]) == 0
    text = report.read_text()
    assert "| box-close-v3 |" in text and "Close Box: 29.33, 18, 52, 33.33" in text
    assert (tmp_path / "results/table1.png").stat().st_size > 1000

    # The same cell again, from scratch, with its data and prior cached: it runs only lerobot-eval
    # and records the commands that made what it reused, as they were recorded beside them.
    work = work.resolve()
    motions, prior = (
        bench.dataset_dir(work, "box-close-v3", "motion", 50),
        bench.prior_dir(work, "box-close-v3", 1, 50, "base"),
    )
    assert cell["reused_artifacts"] == []  # the first run made both itself
    made_by = {
        str(motions): [c for c in cell["commands"] if f"--root={motions}" in c.split()],
        str(prior): [c for c in cell["commands"] if f"--output_dir={prior}" in c.split()],
    }
    assert all(len(commands) == 1 for commands in made_by.values())
    cell_path.unlink()
    assert bench.main(arguments) == 0
    rerun = json.loads(cell_path.read_text())
    assert [Path(c.split()[0]).name for c in rerun["commands"]] == ["lerobot-eval"]
    assert {e["artifact"]: e["commands"] for e in rerun["reused_artifacts"]} == made_by

    # A cached prior that another command made (here: another seed) is refused, not reused.
    record = bench.command_record(bench.training_log(prior))
    recorded_command = record.read_text()
    record.write_text(recorded_command.replace(" --seed=1 ", " --seed=2 "))
    try:
        cell_path.unlink()
        capsys.readouterr()
        assert bench.main(arguments) == 1
        output = capsys.readouterr().out
        assert f"{prior} is cached, but it was made by" in output and "--seed=2" in output
        assert not cell_path.exists()
    finally:  # the prior stays reusable for the module's other cells
        record.write_text(recorded_command)


def test_cells_written_before_the_record_get_the_commands_that_made_their_reused_artifacts(tmp_path, capsys):
    """An MM cell evaluates a prior that the CoDiG cell of its seed trained: `bench artifacts` copies
    that command (and the motion demos' collection) into the MM cell and says it added them."""
    work, results, task = tmp_path / "work", tmp_path / "results", "door-open-v3"
    visual, motions = bench.dataset_dir(work, task, "visual", 10), bench.dataset_dir(work, task, "motion", 50)
    prior = bench.prior_dir(work, task, 1, 50, "base")
    collect = {
        root: f"/a/venv/bin/codig-collect-metaworld --task={task} --root={root}" for root in (visual, motions)
    }
    train_prior = f"/a/venv/bin/lerobot-train --policy.type=codig_motion --output_dir={prior} --seed=1"
    evaluate = f"/b/venv/bin/lerobot-eval --policy.path={prior}/checkpoints/last/pretrained_model"
    codig = [collect[visual], collect[motions], train_prior, "lerobot-train --policy.type=codig_guidance"]
    write_cells(results, task, {"codig": {1: 40.0}}, commands=codig)
    write_cells(results, task, {"mm": {1: 30.0}}, commands=[evaluate])
    arguments = ["artifacts", f"--work={work}", f"--results={results}"]
    assert bench.main(arguments) == 0
    assert "added the reused artifacts' commands to 2 cell file(s)" in capsys.readouterr().out
    mm = json.loads(bench.cell_file(results, task, "mm", 1).read_text())
    assert mm["reused_artifacts"] == [
        {
            "artifact": str(motions),
            "commands": [collect[motions]],
            "recorded_in": [f"{task}__codig__seed1.json"],
        },
        {"artifact": str(prior), "commands": [train_prior], "recorded_in": [f"{task}__codig__seed1.json"]},
    ]
    assert mm["reused_artifacts_added_by"]["command"] == "python -m lerobot_codig.bench " + " ".join(
        arguments
    )
    assert json.loads(bench.cell_file(results, task, "codig", 1).read_text())["reused_artifacts"] == []
    assert bench.main(arguments) == 0
    assert "to 0 cell file(s)" in capsys.readouterr().out

    # The record beside an artifact describes it as it is now, which a later cell may have rebuilt
    # with another command: a running cell reports the record (it checked it against its own
    # command); a backfill of an older cell prefers the cell files, which name every command that
    # made the artifact, and takes the record only where no cell file names one.
    rebuilt = train_prior.replace("/a/venv", "/c/venv").replace("--seed=1", "--seed=1 --log_freq=9")
    record = bench.command_record(bench.training_log(prior))
    record.parent.mkdir(parents=True)
    record.write_text(rebuilt + "\n")
    from_record = {"artifact": str(prior), "commands": [rebuilt], "recorded_in": [str(record)]}
    assert bench.reused_artifacts(work, results, task, "mm", 1, [evaluate])[1] == from_record
    assert bench.reused_artifacts(work, results, task, "mm", 1, [evaluate], cell_files_first=True)[1] == {
        "artifact": str(prior),
        "commands": [train_prior],
        "recorded_in": [f"{task}__codig__seed1.json"],
    }
    assert bench.main([*arguments, "--again"]) == 0
    assert "to 2 cell file(s)" in capsys.readouterr().out
    assert json.loads(bench.cell_file(results, task, "mm", 1).read_text())["reused_artifacts"][1][
        "commands"
    ] == [train_prior]
    bench.cell_file(results, task, "codig", 1).unlink()
    assert bench.main([*arguments, "--again"]) == 0
    capsys.readouterr()
    again = json.loads(bench.cell_file(results, task, "mm", 1).read_text())["reused_artifacts"]
    assert again == [{"artifact": str(motions), "commands": [], "recorded_in": []}, from_record]
    # Another worktree's venv runs the same command; another option does not.
    assert bench.same_command(train_prior, train_prior.replace("/a/venv", "/c/venv"))
    assert not bench.same_command(train_prior, train_prior.replace("--seed=1", "--seed=2"))


def test_only_the_smoke_scale_evaluates_without_lerobots_async_env_workers(tmp_path, monkeypatch):
    """The cpu scale's lerobot-eval command is the one its committed cells ran (so new cells stay
    comparable with them); the smoke scale adds only the flag that keeps its envs in one process."""
    committed = json.loads(
        (Path(__file__).parents[1] / "results/metaworld/cells/box-close-v3__codig__seed1.json").read_text()
    )
    (recorded,) = [c for c in committed["commands"] if Path(c.split()[0]).name == "lerobot-eval"]
    checkpoint, eval_dir = tmp_path / "pretrained_model", tmp_path / "eval"
    recorded = re.sub(r"--policy\.path=\S+", f"--policy.path={checkpoint}", recorded)
    recorded = re.sub(r"--output_dir=\S+", f"--output_dir={eval_dir}", recorded)

    def run_without_evaluating(runner, command, log):  # records the command, writes what eval would
        runner.commands.append(" ".join(command))
        eval_dir.mkdir()
        (eval_dir / "eval_info.json").write_text("{}")
        return 0.0

    monkeypatch.setattr(bench.CellRunner, "run", run_without_evaluating)
    commands = {}
    for name in ("cpu", "smoke"):
        runner = bench.CellRunner(work=tmp_path, results=tmp_path, scale=bench.SCALES[name], commit="test")
        runner.evaluate(checkpoint, "box-close-v3", 1000, runner.scale.eval_episodes, [], eval_dir)
        (commands[name],) = runner.commands
    assert bench.same_command(recorded, commands["cpu"])
    assert "use_async_envs" not in commands["cpu"]
    assert "--eval.use_async_envs=false" in commands["smoke"].split()


def test_report_counts_cells_from_before_the_scale_recorded_async_envs_as_lerobots_default(tmp_path):
    from lerobot_codig.bench_report import write_report

    results, report = tmp_path / "results", tmp_path / "RESULTS.md"
    scale = {"name": "cpu", "eval_batch_size": 10}
    write_cells(results, "box-close-v3", {"dit": {1: 30.0}}, scale=scale)  # written before the field
    write_cells(results, "box-close-v3", {"codig": {1: 40.0}}, scale=scale | {"eval_async_envs": True})
    write_cells(results, "door-open-v3", {"dit": {1: 30.0}}, scale=scale | {"eval_async_envs": False})
    assert write_report(results, report) == 0
    (used,) = [line for line in report.read_text().splitlines() if line.startswith("Scales used: ")]
    scales = used.removeprefix("Scales used: ").split("; ")
    assert len(scales) == 2  # the first two cells ran the same protocol
    assert [json.loads(scale)["eval_async_envs"] for scale in scales] == [False, True]


def test_unknown_rows_and_tasks_are_rejected(capsys):
    with pytest.raises(SystemExit):
        bench.main(["run", "--rows=codig,nonsense"])
    assert "unknown row 'nonsense'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["run", "--tasks=pick-place-v3"])
    assert "not one of the benchmark tasks" in capsys.readouterr().err


@pytest.mark.slow
def test_guidance_scale_study_on_validation_seeds(smoke_work, tmp_path, capsys):
    """w = 0 must sample the frozen prior exactly: the same per-episode rewards as the MM row's policy
    on the same validation seeds. The study is resumable and never touches the evaluation seeds."""
    work, results = smoke_work[0], tmp_path / "results"
    common = [f"--work={work}", f"--results={results}", "--scale=smoke"]
    assert bench.main(smoke_cell_arguments("codig", work, results)) == 0
    cell = json.loads((results / "cells/box-close-v3__codig__seed1.json").read_text())
    # It collected its visual demos and trained its guidance; the MM cell's motion demos and prior it reused.
    motions, prior = (
        bench.dataset_dir(work.resolve(), "box-close-v3", "motion", 50),
        bench.prior_dir(work.resolve(), "box-close-v3", 1, 50, "base"),
    )
    assert [entry["artifact"] for entry in cell["reused_artifacts"]] == [str(motions), str(prior)]
    assert [Path(command.split()[0]).name for command in cell["commands"]] == [
        "codig-collect-metaworld",
        "lerobot-train",
        "lerobot-eval",
    ]
    study = ["guidance-scale", "--task=box-close-v3", "--row=codig", "--scales=0,1", "--episodes=2", *common]
    assert bench.main(study) == 0
    result = json.loads((results / "guidance_scale/box-close-v3__codig__seed1.json").read_text())
    assert result["validation_seeds"] == [500, 501] and sorted(result["scales"]) == ["0", "1"]
    assert "--seed=500" in result["scales"]["0"]["commands"][0]
    assert "--policy.guidance_scale=0.0" in result["scales"]["0"]["commands"][0]
    # A second invocation adds its value and records its own command next to it.
    assert bench.main([*study[:3], "--scales=0.5", *study[4:]]) == 0
    result = json.loads((results / "guidance_scale/box-close-v3__codig__seed1.json").read_text())
    assert "--scales=0,1" in result["scales"]["1"]["command"]
    assert "--scales=0.5" in result["scales"]["0.5"]["command"] and "--scales=0.5" in result["command"]

    # Same observations and initial noise: w = 0 gives the prior's actions bitwise, w = 1 does not. (Through
    # lerobot-eval the two policies draw different noise: building them consumes the global RNG differently.)
    prior = work / "priors/box-close-v3/seed1/motion50/checkpoints/last/pretrained_model"
    composed = work / "runs/box-close-v3/seed1/codig/train/checkpoints/last/pretrained_model"
    visual = LeRobotDataset("local/visual10", root=work / "data/box-close-v3/visual10")
    chunks = {}
    for name, checkpoint, overrides in [
        ("prior", prior, []),
        ("w0", composed, ["--guidance_scale=0"]),
        ("w1", composed, ["--guidance_scale=1"]),
    ]:
        sampler = [flag.replace("--policy.", "--") for flag in bench.SCALES["smoke"].eval_sampler]
        config = PreTrainedConfig.from_pretrained(checkpoint, cli_overrides=sampler + overrides)
        policy = get_policy_class(config.type).from_pretrained(checkpoint, config=config).eval()
        preprocessor, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
        frames = LeRobotDataset(
            "local/visual10",
            root=visual.root,
            delta_timestamps=resolve_delta_timestamps(policy.config, visual.meta),
        )
        batch = preprocessor(torch.utils.data.default_collate([frames[i] for i in (0, 20, 40)]))
        noise = torch.randn(
            3,
            policy.config.horizon,
            policy.config.action_feature.shape[0],
            generator=torch.Generator().manual_seed(0),
        )
        torch.manual_seed(0)  # for the scheduler's own draws, if any
        chunks[name] = policy.predict_action_chunk(batch, noise=noise)
    assert torch.equal(chunks["w0"], chunks["prior"])
    assert (
        chunks["w1"] - chunks["prior"]
    ).abs().max() > 1e-4  # the (briefly) trained guidance moves the samples

    capsys.readouterr()
    assert bench.main(study) == 0
    assert "w=0: done" in capsys.readouterr().out
    report = tmp_path / "RESULTS.md"
    assert bench.main(["report", f"--results={results}", f"--output={report}"]) == 0
    assert "| box-close-v3 | CoDiG | 1 | 500-501 (2 episodes) |" in report.read_text()
    with pytest.raises(SystemExit, match="validation seeds must lie in"):
        bench.main([*study, "--seed-start=999"])
    with pytest.raises(SystemExit, match="only for codig_guidance rows"):
        bench.main(["guidance-scale", "--row=dit", *common])


@pytest.mark.slow
def test_checkpoint_study_retrains_the_cell_and_scores_each_checkpoint_on_validation_seeds(
    smoke_work, tmp_path, capsys
):
    """The retrain is the cell's network (same losses, bitwise the same final weights), saved along
    the way; each checkpoint is evaluated on validation seeds, once, even over two invocations."""
    from safetensors.torch import load_file

    work, results = smoke_work[0], tmp_path / "results"
    common = [f"--work={work}", f"--results={results}", "--scale=smoke"]
    assert bench.main(smoke_cell_arguments("codig", work, results)) == 0
    study = ["checkpoints", "--task=box-close-v3", "--row=codig", "--every=2", "--episodes=2", *common]
    assert bench.main(study) == 0
    result = json.loads((results / "checkpoints/box-close-v3__codig__seed1.json").read_text())
    assert result["validation_seeds"] == [500, 501] and sorted(result["checkpoints"]) == ["2", "4"]
    losses = result["training"]["losses"]
    assert losses["trained"]["same_as_cell"] is True and losses["prior"]["same_as_cell"] is True
    assert len(losses["trained"]["losses"]) == 4
    (train,) = result["training"]["commands"]  # the prior and demos are the cell's, reused
    assert "--save_freq=2" in train.split() and f"--output_dir={work.resolve()}/checkpoints/" in train
    # The cell's own training command, recorded beside its run (an earlier test may have trained it).
    cell_train = bench.command_record(
        bench.training_log(work / "runs/box-close-v3/seed1/codig/train")
    ).read_text()
    differs = {flag.split("=")[0] for flag in set(train.split()) ^ set(cell_train.split())}
    assert differs == {"--output_dir", "--save_freq"}
    for step in ("2", "4"):
        (evaluation,) = result["checkpoints"][step]["commands"]
        assert (
            "--seed=500" in evaluation.split() and f"checkpoints/00000{step}/pretrained_model" in evaluation
        )

    retrained = work / "checkpoints/box-close-v3/seed1/codig/train/checkpoints"
    final = load_file(retrained / "000004/pretrained_model/model.safetensors")
    early = load_file(retrained / "000002/pretrained_model/model.safetensors")
    cells = load_file(
        bench.last_checkpoint(work / "runs/box-close-v3/seed1/codig/train") / "model.safetensors"
    )
    assert final.keys() == cells.keys() and all(torch.equal(final[k], cells[k]) for k in final)
    assert any(not torch.equal(final[k], early[k]) for k in final if "guidance" in k)

    capsys.readouterr()
    assert bench.main(study) == 0  # resumes: nothing retrained or re-evaluated
    assert "step 2: done" in capsys.readouterr().out
    assert json.loads((results / "checkpoints/box-close-v3__codig__seed1.json").read_text()) == result
    # Without its result file, the cached retrain is scored again and named as reused, with its command.
    (results / "checkpoints/box-close-v3__codig__seed1.json").unlink()
    assert bench.main(study) == 0
    rescored = json.loads((results / "checkpoints/box-close-v3__codig__seed1.json").read_text())
    assert rescored["training"]["commands"] == [] and rescored["training"]["train_wall_s"] is None
    assert rescored["training"]["reused_artifacts"][-1]["commands"] == [train]
    assert {step: scored["per_episode_success"] for step, scored in rescored["checkpoints"].items()} == {
        step: scored["per_episode_success"] for step, scored in result["checkpoints"].items()
    }
    report = tmp_path / "RESULTS.md"
    assert bench.main(["report", f"--results={results}", f"--output={report}"]) == 0
    row = f"| box-close-v3 | CoDiG | 1 | 500-501 (2 episodes) | {result['checkpoints']['2']['success_rate']:.0f} |"
    assert row in report.read_text() and "| yes / yes |" in report.read_text()
    with pytest.raises(SystemExit, match="pass a divisor of 4"):
        bench.main([*study, "--every=3"])
    with pytest.raises(SystemExit, match="measured every 2 steps"):
        bench.main([*study, "--every=1"])
    with pytest.raises(SystemExit, match="trains the shared motion prior"):
        bench.main(["checkpoints", "--row=mm", *common])


def test_fisher_exact_p_matches_known_values():
    assert fisher_exact_p(3, 50, 0, 50) == pytest.approx(8 / 33)  # 0.2424: 3 of 3 successes in one row
    assert fisher_exact_p(10, 50, 30, 50) == pytest.approx(8.3e-05, rel=0.01)
    assert fisher_exact_p(45, 50, 44, 50) == pytest.approx(1.0)
    assert fisher_exact_p(0, 50, 0, 50) == pytest.approx(1.0)
    scipy_stats = pytest.importorskip("scipy.stats")
    for a, b in [(0, 5), (12, 20), (49, 40), (25, 25), (7, 1)]:
        expected = scipy_stats.fisher_exact([[a, 50 - a], [b, 50 - b]])[1]
        assert fisher_exact_p(a, 50, b, 50) == pytest.approx(expected, rel=1e-6)


def test_holm_adjusted_p_values_match_a_hand_computation():
    from lerobot_codig.bench_report import holm_adjusted

    # Sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 -> raised to 0.06 (monotone).
    assert holm_adjusted([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm_adjusted([0.9, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm_adjusted([0.02]) == pytest.approx([0.02])  # one test: unchanged
    assert holm_adjusted([]) == []


def test_p_values_never_print_on_the_wrong_side_of_the_five_percent_threshold():
    from lerobot_codig.bench_report import p_text

    assert p_text(0.0492504) == "0.049"  # two decimals would read "0.05" beside "significant"
    assert p_text(0.04996) == "0.04996"  # "0.050" and "0.0500" would still read as 5%
    assert p_text(0.0574) == "0.06"  # already on the right side: two decimals
    assert p_text(0.05) == "0.05"  # exactly at the threshold is not below it
    assert p_text(0.77) == "0.77"
    assert p_text(1.0) == "1.00"
    assert p_text(8.5e-04) == "8.5e-04"


def test_report_with_three_training_seeds_shows_spread_and_per_seed_ordering(tmp_path):
    """Three seeds switch a cell to mean ± sd, the plot to per-seed dots, and the verdict adds how
    often CoDiG's ordering holds seed by seed (the pooled Fisher test ignores between-seed spread).
    A comparison uses only the training seeds both rows have, and its verdict is Holm-corrected over
    all the comparisons listed."""
    from lerobot_codig.bench_report import write_report

    results = tmp_path / "results"
    rates = {"codig": {1: 60.0, 2: 40.0, 3: 50.0}, "dit": {1: 32.0, 2: 44.0, 3: 30.0}, "mm": {1: 32.0}}
    rates |= {"dit_x2": {1: 38.0}, "diffusion": {1: 38.0}}  # raw p = 0.045 each
    write_cells(results, "drawer-open-v3", rates)
    report = tmp_path / "RESULTS.md"
    assert write_report(results, report) == 0
    text = report.read_text()
    table_row = next(line for line in text.splitlines() if line.startswith("| drawer-open-v3 |"))
    dit, dit_x2, codig = table_row.split(" | ")[1:4]
    assert (dit, dit_x2, codig) == ("35.3 ± 7.6 (n=3)", "38", "50.0 ± 10.0 (n=3)")
    assert (
        "CoDiG beats DiT: 75/150 vs 53/150 (50% vs 35%; Fisher exact p = 0.01, Holm-adjusted 0.04: significant at 5%); "
        "CoDiG higher on 2 of 3 training seeds (seed 1: 60 vs 32, seed 2: 40 vs 44, seed 3: 50 vs 30)."
    ) in text
    # MM has only seed 1: CoDiG is compared on seed 1 alone, with no per-seed clause.
    assert (
        "CoDiG beats its prior alone (MM): 30/50 vs 16/50 (60% vs 32%; Fisher exact p = 8.8e-03, "
        "Holm-adjusted 0.04: significant at 5%)." in text
    )
    # Unadjusted, p = 0.045 would read as significant; among four comparisons it is not.
    assert (
        "CoDiG beats DiT x2: 30/50 vs 19/50 (60% vs 38%; Fisher exact p = 0.04, "
        "Holm-adjusted 0.09: not significant at 5%)." in text
    )
    assert (results / "table1.png").stat().st_size > 1000


def test_report_tests_table_2s_scaling_claim_between_the_smallest_and_largest_prior(tmp_path):
    """The paper's Table 2 claim (CoDiG improves with more motion-only demos) gets a verdict of its
    own: the 100-motion prior's CoDiG against the 10-motion one's, on the seeds both have."""
    from lerobot_codig.bench_report import write_report

    results = tmp_path / "results"
    rates = {"codig_m100": {1: 90.0, 2: 80.0, 3: 70.0}, "codig_m10": {1: 60.0, 2: 70.0}}
    write_cells(results, "door-close-v3", rates)
    report = tmp_path / "RESULTS.md"
    assert write_report(results, report) == 0
    # The only comparison listed, so Holm leaves its p unchanged; seed 3 has no 10(10) cell to pair.
    assert (
        "- door-close-v3: CoDiG 10(100) beats CoDiG 10(10): 85/100 vs 65/100 (85% vs 65%; Fisher exact "
        "p = 1.7e-03, Holm-adjusted 1.7e-03: significant at 5%); CoDiG 10(100) higher on 2 of 2 training "
        "seeds (seed 1: 90 vs 60, seed 2: 80 vs 70)."
    ) in report.read_text()


def test_report_shows_the_loss_at_the_end_of_training(tmp_path):
    """The last logged loss and its change over the last quarter of the steps; a cell without
    recorded losses shows as missing."""
    from lerobot_codig.bench_report import write_report

    results = tmp_path / "results"
    losses = [0.9, 0.5, 0.3, 0.2, 0.15, 0.12, 0.11, 0.10]  # three quarters in: 0.12
    trained = {"trained": {"steps": 8, "log_every_steps": 1, "losses": losses}}
    write_cells(results, "door-open-v3", {"dit": {1: 10.0}}, training_losses=trained)
    write_cells(results, "door-open-v3", {"codig": {1: 10.0}})
    assert write_report(results, tmp_path / "RESULTS.md") == 0
    text = (tmp_path / "RESULTS.md").read_text()
    section = text.split("## Diagnostic: is training over when the schedule ends?")[1]
    row = next(line for line in section.splitlines() if line.startswith("| door-open-v3 | 1 |"))
    assert row.split(" | ")[2:4] == ["0.100 (-17%)", "—"]  # DiT, DiT x2 (not run)
    assert row.split(" | ")[4] == "—"  # CoDiG ran, but recorded no losses


def test_report_sets_the_pretraining_start_point_beside_the_pretrained_dit(tmp_path):
    """The MM x2 and CoDiG (x2 prior) diagnostic cells get a line per training seed beside MM,
    CoDiG, DiT x2 and DiT x2 Pt. of that seed, and an unadjusted test against DiT x2 Pt. over the
    seeds both have; seeds without a diagnostic cell get no line."""
    from lerobot_codig.bench_report import write_report

    results = tmp_path / "results"
    rates = {"mm_x2": {2: 30.0}, "codig_px2": {2: 20.0}, "dit_x2_pt": {1: 58.0, 2: 50.0}, "codig": {2: 12.0}}
    write_cells(results, "door-open-v3", rates | {"mm": {2: 6.0}})
    assert write_report(results, tmp_path / "RESULTS.md") == 0
    section = (tmp_path / "RESULTS.md").read_text().split("## Diagnostic: what DiT x2 Pt. gets from")[1]
    section = section.split("\n## ")[0]
    assert "| task | seed | MM | CoDiG | MM x2 | CoDiG (x2 prior) | DiT x2 | DiT x2 Pt. |" in section
    lines = [line for line in section.splitlines() if line.startswith("| door-open-v3 |")]
    assert lines == ["| door-open-v3 | 2 | 6 | 12 | 30 | 20 | — | 50 |"]
    # Seed 1 has DiT x2 Pt. only, so the test uses seed 2's 50 episodes: 10/50 vs 25/50.
    assert (
        "- door-open-v3: CoDiG (x2 prior) vs DiT x2 Pt.: 10/50 vs 25/50 (seed 2; Fisher exact p = "
        f"{fisher_exact_p(10, 50, 25, 50):.1e}, unadjusted)." in section
    )
    assert (
        "- door-open-v3: CoDiG (x2 prior) vs MM x2: 10/50 vs 15/50 (seed 2; Fisher exact p = 0.36" in section
    )


def test_a_row_can_compose_with_a_prior_of_another_size(tmp_path):
    """CoDiG (x2 prior) trains the tiny guidance but composes with the x2 motion model, the one
    DiT x2 Pt. starts from and MM x2 evaluates: all three share one cached prior."""
    runner = bench.CellRunner(work=tmp_path, results=tmp_path, scale=bench.SCALES["cpu"])
    x2_option = bench.SCALES["cpu"].dit_x2_overrides[0]
    assert x2_option not in runner.row_options(bench.ROWS["codig_px2"])
    assert x2_option in runner.row_options(bench.ROWS["dit_x2_pt"])
    priors = {
        bench.prior_dir(tmp_path, "t", 1, r.motion_demos, r.prior_network_size)
        for r in (bench.ROWS["codig_px2"], bench.ROWS["dit_x2_pt"], bench.ROWS["mm_x2"])
    }
    assert priors == {tmp_path / "priors/t/seed1/motion50_x2"}
    assert bench.ROWS["codig"].prior_network_size == "base"


@pytest.mark.parametrize("scale", ["cpu", "gpu"])
def test_every_trained_row_shares_the_schedule_and_chunking(tmp_path, scale):
    """The rows differ only in what the paper varies: LeRobot's diffusion gets the same warmup as the
    codig_* rows (its preset's 500 steps would be a third of the CPU run) and the same chunking."""
    runner = bench.CellRunner(work=tmp_path, results=tmp_path, scale=bench.SCALES[scale])
    steps = bench.SCALES[scale].steps
    codig_defaults = PreTrainedConfig.get_choice_class("codig_dit")()
    for name, row in bench.ROWS.items():
        options = dict(option.split("=", 1) for option in runner.row_options(row))
        # A diagnostic's longer schedule keeps the shape: warmup a tenth of its steps, at most 500.
        warmup = min(500, row.steps_factor * steps // 10)
        assert options["--policy.scheduler_warmup_steps"] == str(warmup), name
        if row.policy_type == "diffusion":
            assert options["--policy.horizon"] == str(codig_defaults.horizon)
            assert options["--policy.n_action_steps"] == str(codig_defaults.n_action_steps)
            assert options["--policy.pretrained_backbone_weights"] == "null"  # offline


def test_logged_losses_reads_lerobot_train_logs_between_progress_bars(tmp_path):
    """Lines as `lerobot-train` writes them: tqdm's carriage-return progress bar runs into the log
    lines, and steps are abbreviated (1K, 2K), so the order of the lines gives the step."""
    run = tmp_path / "train"
    (run / "checkpoints/last/pretrained_model").mkdir(parents=True)
    (tmp_path / "train.log").write_text(
        "Training:   5%|| 76/1500 [00:28<09:26,  2.51step/s]\r"
        "INFO 2026-12-15 00:27:28 ot_train.py:641 step:75 smpl:5K ep:54 epch:5.37 loss:0.942 grdn:3.984 "
        "lr:2.5e-05 updt_s:0.130 data_s:0.239 smp/s:173\n"
        "00:00,  3.00step/s]INFO 2026-12-15 00:36:07 ot_train.py:641 step:2K smpl:96K ep:1K epch:107.38 "
        "loss:0.041 grdn:2.079 lr:2.5e-07 updt_s:0.118 data_s:0.223 smp/s:188\n"
    )
    assert bench.logged_losses(run / "checkpoints/last/pretrained_model") == [0.942, 0.041]
    assert bench.logged_losses(tmp_path / "elsewhere/checkpoints/last/pretrained_model") == []


def test_a_longer_diagnostic_schedule_trains_only_the_rows_own_network(tmp_path):
    """CoDiG (4x steps), DiT x2 Pt. (4x steps) and DiT (4x steps) train their visual stage for four
    times the CPU scale's steps, on the very priors CoDiG and DiT x2 Pt. use (DiT has none), and a
    longer prior is refused."""
    cpu = bench.SCALES["cpu"]
    runner = bench.CellRunner(work=tmp_path, results=tmp_path, scale=cpu)
    for long, usual in (("codig_4x", "codig"), ("dit_x2_pt_4x", "dit_x2_pt"), ("dit_4x", "dit")):
        long_row, usual_row = bench.ROWS[long], bench.ROWS[usual]
        assert long_row.training_steps(cpu) == 4 * usual_row.training_steps(cpu) == 4 * cpu.steps
        assert bench.prior_dir(tmp_path, "t", 1, long_row.motion_demos, long_row.prior_network_size) == (
            bench.prior_dir(tmp_path, "t", 1, usual_row.motion_demos, usual_row.prior_network_size)
        )
        differing = set(runner.row_options(long_row)) ^ set(runner.row_options(usual_row))
        assert differing == {"--policy.scheduler_warmup_steps=500", "--policy.scheduler_warmup_steps=150"}
    assert bench.ROWS["mm"].training_steps(cpu) == cpu.motion_steps
    with pytest.raises(ValueError, match="steps_factor=2 on a codig_motion row"):
        bench.Row("MM longer", "codig_motion", motion_demos=50, steps_factor=2)


def test_report_sets_the_longer_guidance_beside_the_rows_it_explains(tmp_path):
    """A CoDiG (4x steps) cell gets a line beside CoDiG and DiT x2 Pt. of its seed, and tests against
    each; DiT x2 Pt. (4x steps), not run, shows as a dash and is tested against nothing."""
    from lerobot_codig.bench_report import write_report

    results = tmp_path / "results"
    rates = {"codig_4x": {1: 40.0}, "codig": {1: 12.0, 2: 22.0}, "dit_x2_pt": {1: 58.0}, "mm": {1: 6.0}}
    write_cells(results, "door-open-v3", rates)
    assert write_report(results, tmp_path / "RESULTS.md") == 0
    text = (tmp_path / "RESULTS.md").read_text()
    assert "## Diagnostic: what DiT x2 Pt. gets from" not in text  # none of its diagnostic cells ran
    section = text.split("## Diagnostic: does the guidance catch up when it trains longer?")[1]
    section = section.split("\n## ")[0]
    header = "| task | seed | MM | DiT | CoDiG | DiT x2 Pt. | DiT (4x steps) | CoDiG (4x steps) | DiT x2 Pt. (4x steps) |"
    assert header in section
    assert [line for line in section.splitlines() if line.startswith("| door-open-v3 |")] == [
        "| door-open-v3 | 1 | 6 | — | 12 | 58 | — | 40 | — |"
    ]
    tests = [line for line in section.splitlines() if line.startswith("- door-open-v3:")]
    assert tests == [
        f"- door-open-v3: CoDiG (4x steps) vs CoDiG: 20/50 vs 6/50 (seed 1; Fisher exact p = "
        f"{fisher_exact_p(20, 50, 6, 50):.1e}, unadjusted).",
        f"- door-open-v3: CoDiG (4x steps) vs DiT x2 Pt.: 20/50 vs 29/50 (seed 1; Fisher exact p = "
        f"{fisher_exact_p(20, 50, 29, 50):.2f}, unadjusted).",
    ]
