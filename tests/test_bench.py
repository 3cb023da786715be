"""The Table 1/2 runner end to end at its smoke scale: one cell through the real collector,
lerobot-train and lerobot-eval, a resumed run that skips it, and the generated report."""

from __future__ import annotations

import json

import pytest

from lerobot_codig import bench


@pytest.mark.slow
def test_one_cell_then_resume_then_report(tmp_path, capsys):
    arguments = ["run", "--scale=smoke", "--tasks=box-close-v3", "--rows=mm", f"--work={tmp_path / 'work'}",
                 f"--results={tmp_path / 'results'}", "--stop-on-error"]
    assert bench.main(arguments) == 0
    cell = json.loads((tmp_path / "results/cells/box-close-v3__mm__seed1.json").read_text())
    assert cell["row"] == "mm" and cell["policy_type"] == "codig_motion" and cell["motion_demos"] == 50
    assert cell["episodes"] == 2 and 0 <= cell["success_rate"] <= 100
    assert cell["eval_seeds"] == [1000, 1001]  # held out: demonstrations use seeds 0..999
    assert any(command.split()[0].endswith("lerobot-eval") for command in cell["commands"])
    assert len(cell["git_commit"]) >= 7 and cell["machine"]["cores"] >= 1

    capsys.readouterr()
    assert bench.main(arguments) == 0
    assert "1/1 cells done; running 0" in capsys.readouterr().out

    report = tmp_path / "RESULTS.md"
    assert bench.main(["report", f"--results={tmp_path / 'results'}", f"--output={report}"]) == 0
    text = report.read_text()
    assert "| box-close-v3 |" in text and "Close Box: 29.33, 18, 52, 33.33" in text
    assert (tmp_path / "results/table1.png").stat().st_size > 1000


def test_unknown_rows_and_tasks_are_rejected(capsys):
    with pytest.raises(SystemExit):
        bench.main(["run", "--rows=codig,nonsense"])
    assert "unknown row 'nonsense'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["run", "--tasks=pick-place-v3"])
    assert "not one of the benchmark tasks" in capsys.readouterr().err
