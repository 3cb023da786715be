"""RESULTS.md and plots from the cell files written by ``python -m lerobot_codig.bench run``.

Every number in the report is read from ``<results>/cells/*.json``; the paper's numbers are the
published Tables 1 and 2 (RLBench), shown beside the MetaWorld analogue of each task.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from lerobot_codig.bench import ROWS, SCALES, TABLE1_ROWS, TABLE2_ROWS, TASKS, Scale

# The verdicts' level, applied to Holm-adjusted p-values.
SIGNIFICANCE_LEVEL = 0.05

# MetaWorld task -> (RLBench task of the paper, how close the analogue is).
PAPER_TASK = {
    "box-close-v3": ("Close Box", "same skill"),
    "door-open-v3": ("Open Door", "same skill"),
    "door-close-v3": ("Close Door", "same skill"),
    "basketball-v3": ("Basketball in Hoop", "same skill"),
    "drawer-open-v3": ("Open Fridge", "loose: pull an articulated part open"),
    "drawer-close-v3": ("Close Fridge", "loose: push an articulated part closed"),
}
# Success rates (%) as published: Table 1 (DiT, DiT x2, CoDiG, MM) and Table 2.
PAPER_TABLE1 = {
    "Close Box": {"dit": 29.33, "dit_x2": 18, "codig": 52, "mm": 33.33},
    "Open Door": {"dit": 24, "dit_x2": 27.33, "codig": 20.67, "mm": 7.33},
    "Close Door": {"dit": 2, "dit_x2": 1.33, "codig": 0.67, "mm": 0.67},
    "Basketball in Hoop": {"dit": 0.66, "dit_x2": 2, "codig": 10, "mm": 2},
    "Open Fridge": {"dit": 0.66, "dit_x2": 1.33, "codig": 2, "mm": 0},
    "Close Fridge": {"dit": 53.33, "dit_x2": 52, "codig": 54, "mm": 46},
}
PAPER_TABLE2 = {
    "Close Box": {"codig_m10": 52, "codig": 50.67, "codig_m100": 56.67, "mm": 33.33, "dit_x2_pt": 38.67},
    "Open Door": {"codig_m10": 20.67, "codig": 18, "codig_m100": 18.67, "mm": 7.33, "dit_x2_pt": 3.33},
    "Close Door": {"codig_m10": 0.67, "codig": 2, "codig_m100": 2.67, "mm": 0.67, "dit_x2_pt": 2.67},
    "Basketball in Hoop": {"codig_m10": 10, "codig": 9.33, "codig_m100": 9.33, "mm": 2, "dit_x2_pt": 3.33},
    "Open Fridge": {"codig_m10": 2, "codig": 0, "codig_m100": 0, "mm": 0, "dit_x2_pt": 2},
    "Close Fridge": {"codig_m10": 54, "codig": 58.67, "codig_m100": 44, "mm": 46, "dit_x2_pt": 54},
}
TABLE2_LABELS = {
    "codig_m10": "CoDiG 10(10)",
    "codig": "CoDiG 10(50)",
    "codig_m100": "CoDiG 10(100)",
    "mm": "MM 0(50)",
    "dit_x2_pt": "DiT x2 Pt. 10(50)",
    "dit_v50": "DiT 50 visual",
}


def load_cells(results: Path) -> dict[tuple[str, str], list[dict]]:
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for file in sorted((results / "cells").glob("*.json")):
        cell = json.loads(file.read_text())
        cells[(cell["task"], cell["row"])].append(cell)
    return cells


def summary(cells: list[dict]) -> str:
    if not cells:
        return "—"
    rates = [cell["success_rate"] for cell in cells]
    if len(rates) >= 3:
        return f"{statistics.mean(rates):.1f} ± {statistics.stdev(rates):.1f} (n={len(rates)})"
    return " / ".join(f"{rate:.0f}" for rate in rates) + (f" (n={len(rates)})" if len(rates) > 1 else "")


def mean_rate(cells: list[dict]) -> float | None:
    return statistics.mean(cell["success_rate"] for cell in cells) if cells else None


def table(cells, rows, labels, paper) -> list[str]:
    header = (
        "| MetaWorld task | "
        + " | ".join(labels[row] for row in rows)
        + " | paper (RLBench analogue): "
        + ", ".join(labels[row] for row in rows if row in next(iter(paper.values())))
        + " |"
    )
    lines = [header, "|" + "---|" * (len(rows) + 2)]
    for task in TASKS:
        if not any(cells.get((task, row)) for row in rows):
            continue
        rlbench, _ = PAPER_TASK[task]
        ours = [summary(cells.get((task, row), [])) for row in rows]
        theirs = ", ".join(f"{paper[rlbench][row]:g}" for row in rows if row in paper[rlbench])
        lines.append(f"| {task} | " + " | ".join(ours) + f" | {rlbench}: {theirs} |")
    return lines


def fisher_exact_p(successes_a: int, n_a: int, successes_b: int, n_b: int) -> float:
    """Two-sided Fisher exact test of equal success probability (sum of tables no likelier than observed)."""
    total_successes, total = successes_a + successes_b, n_a + n_b

    def probability(k: int) -> float:
        return math.comb(n_a, k) * math.comb(n_b, total_successes - k) / math.comb(total, total_successes)

    observed = probability(successes_a)
    support = range(max(0, total_successes - n_b), min(n_a, total_successes) + 1)
    return min(1.0, sum(p for k in support if (p := probability(k)) <= observed * (1 + 1e-9)))


def pooled_successes(cells: list[dict]) -> tuple[int, int]:
    """Successes and episodes over all of a row's cells (every training seed's episodes pooled)."""
    return (
        sum(round(cell["success_rate"] * cell["episodes"] / 100) for cell in cells),
        sum(cell["episodes"] for cell in cells),
    )


def on_shared_seeds(cells, task: str, row: str, other: str) -> tuple[list[dict], list[dict]]:
    """Both rows' cells on the training seeds both rows have, so that neither side gets more seeds'
    episodes; empty lists where they share none."""
    shared = {cell["train_seed"] for cell in cells.get((task, row), [])} & {
        cell["train_seed"] for cell in cells.get((task, other), [])
    }
    return tuple(
        [cell for cell in cells.get((task, name), []) if cell["train_seed"] in shared]
        for name in (row, other)
    )


def cell_at(cells, task: str, row: str, seed: int) -> dict | None:
    """A row's cell at one training seed, if it has run."""
    return next((cell for cell in cells.get((task, row), []) if cell["train_seed"] == seed), None)


def verdicts(cells) -> list[str]:
    """CoDiG against DiT (the paper's comparison), its own prior (does the guidance help?), and each
    other baseline that has run: the larger DiT, the pretrained one, DiT on 5x the paired demos,
    LeRobot's; CoDiG 10(10), whose prior sees no data DiT lacks, against DiT; and CoDiG 10(100)
    against 10(10), the ends of Table 2's scaling claim (more motion-only data helps)."""
    comparisons = (
        ("codig", "CoDiG", "dit", "DiT"),
        ("codig", "CoDiG", "mm", "its prior alone (MM)"),
        ("codig", "CoDiG", "dit_x2", "DiT x2"),
        ("codig", "CoDiG", "dit_x2_pt", "DiT x2 Pt."),
        ("codig", "CoDiG", "dit_v50", "DiT on 50 visual demos"),
        ("codig", "CoDiG", "diffusion", "LeRobot diffusion"),
        ("codig_m10", "CoDiG 10(10)", "dit", "DiT"),
        ("codig_m100", "CoDiG 10(100)", "codig_m10", "CoDiG 10(10)"),
    )
    tested = []
    for task in TASKS:
        for row, row_label, other, label in comparisons:
            ours, baseline = on_shared_seeds(cells, task, row, other)
            if not ours:
                continue
            (wins_a, n_a), (wins_b, n_b) = pooled_successes(ours), pooled_successes(baseline)
            rate_a, rate_b = 100 * wins_a / n_a, 100 * wins_b / n_b
            word = "beats" if rate_a > rate_b else ("ties" if rate_a == rate_b else "loses to")
            text = (
                f"- {task}: {row_label} {word} {label}: {wins_a}/{n_a} vs {wins_b}/{n_b} "
                f"({rate_a:.0f}% vs {rate_b:.0f}%; "
            )
            tested.append((text, fisher_exact_p(wins_a, n_a, wins_b, n_b), ours, baseline, row_label))
    # Many comparisons are listed, so one of them reaching p < 0.05 by chance is likely; the verdict
    # uses Holm's correction over the whole list, which keeps the chance of any false one under 5%.
    adjusted = holm_adjusted([p_value for _, p_value, *_ in tested])
    lines = []
    for (text, p_value, ours, baseline, row_label), p_holm in zip(tested, adjusted, strict=True):
        significance = "significant at 5%" if p_holm < SIGNIFICANCE_LEVEL else "not significant at 5%"
        lines.append(
            f"{text}Fisher exact p = {p_text(p_value)}, Holm-adjusted {p_text(p_holm)}: {significance})"
            + per_seed_comparison(ours, baseline, row_label)
            + "."
        )
    return lines


def p_text(p_value: float) -> str:
    """Two decimals, or more where two would round the value across the verdicts' threshold (0.0492
    would print as "0.05" beside "significant at 5%")."""
    if p_value < 0.01:
        return f"{p_value:.1e}"
    for decimals in range(2, 7):
        text = f"{p_value:.{decimals}f}"
        if (float(text) < SIGNIFICANCE_LEVEL) == (p_value < SIGNIFICANCE_LEVEL):
            return text
    return repr(p_value)


def holm_adjusted(p_values: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input order: the i-th smallest p is multiplied by
    (m - i + 1), and the results are made non-decreasing in that order and capped at 1."""
    order = sorted(range(len(p_values)), key=lambda index: p_values[index])
    adjusted = [1.0] * len(p_values)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[index]))
        adjusted[index] = running
    return adjusted


def per_seed_comparison(cells_a: list[dict], cells_b: list[dict], label_a: str) -> str:
    """With several training seeds, the pooled test above treats every episode as independent and
    so ignores the spread between seeds; say how often the ordering holds seed by seed. The two
    lists hold the same training seeds."""
    rates_a = {cell["train_seed"]: cell["success_rate"] for cell in cells_a}
    rates_b = {cell["train_seed"]: cell["success_rate"] for cell in cells_b}
    shared = sorted(rates_a)
    if len(shared) < 2:
        return ""
    above = sum(rates_a[seed] > rates_b[seed] for seed in shared)
    pairs = ", ".join(f"seed {seed}: {rates_a[seed]:.0f} vs {rates_b[seed]:.0f}" for seed in shared)
    return f"; {label_a} higher on {above} of {len(shared)} training seeds ({pairs})"


# Table 2's plot: the CoDiG rows by the number of motion-only demos their prior saw.
CODIG_BY_MOTION_DEMOS = ((10, "codig_m10"), (50, "codig"), (100, "codig_m100"))


def plot(cells, results: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    tasks = [task for task in TASKS if any(cells.get((task, row)) for row in TABLE1_ROWS)]
    if tasks:
        figure, axis = plt.subplots(figsize=(max(6, 1.6 * len(tasks)), 3.5))
        width = 0.8 / len(TABLE1_ROWS)
        seed_dots_labelled = False
        for index, row in enumerate(TABLE1_ROWS):
            values = [mean_rate(cells.get((task, row), [])) for task in tasks]
            positions = [t + index * width for t in range(len(tasks))]
            axis.bar(positions, [v or 0 for v in values], width, label=ROWS[row].label)
            for position, task, value in zip(positions, tasks, values, strict=True):
                if value is None:  # not run yet: distinct from a measured 0%
                    axis.text(
                        position,
                        1,
                        "not run",
                        rotation=90,
                        fontsize=5,
                        ha="center",
                        va="bottom",
                        color="grey",
                    )
                # One dot per training seed where there are several, so a mean never hides their spread.
                seed_rates = [cell["success_rate"] for cell in cells.get((task, row), [])]
                if len(seed_rates) > 1:
                    axis.scatter(
                        [position] * len(seed_rates),
                        seed_rates,
                        s=8,
                        color="black",
                        zorder=3,
                        label=None if seed_dots_labelled else "one training seed",
                    )
                    seed_dots_labelled = True
        axis.set_xticks([t + 0.4 - width / 2 for t in range(len(tasks))], tasks, rotation=15)
        axis.set_ylabel("success (%)")
        # A fixed scale: tasks and plots compare at a glance, and an all-zero plot keeps its labels in view.
        axis.set_ylim(0, 105)
        axis.set_title("Table 1 on MetaWorld (10 visual demos)")
        axis.legend(fontsize=7)
        figure.tight_layout()
        figure.savefig(results / "table1.png", dpi=120)
        written.append("table1.png")
    tasks = [task for task in TASKS if any(cells.get((task, row)) for _, row in CODIG_BY_MOTION_DEMOS)]
    if tasks:
        figure, axis = plt.subplots(figsize=(5, 3.5))
        for task in tasks:
            points = [(count, mean_rate(cells.get((task, row), []))) for count, row in CODIG_BY_MOTION_DEMOS]
            points = [(x, y) for x, y in points if y is not None]
            (line,) = axis.plot([x for x, _ in points], [y for _, y in points], marker="o", label=task)
            # Points may average different numbers of training seeds: show each seed, as in Table 1.
            for count, row in CODIG_BY_MOTION_DEMOS:
                seed_rates = [cell["success_rate"] for cell in cells.get((task, row), [])]
                if len(seed_rates) > 1:
                    axis.scatter(
                        [count] * len(seed_rates), seed_rates, s=10, marker="x", color=line.get_color()
                    )
        axis.set_xlabel("motion-only demos for the prior")
        axis.set_ylabel("CoDiG success (%)")
        axis.set_ylim(0, 105)
        axis.set_title(
            "Table 2: scaling the motion data (10 visual demos)\nline: mean over training seeds; x: one seed"
        )
        axis.legend(fontsize=7)
        figure.tight_layout()
        figure.savefig(results / "table2.png", dpi=120)
        written.append("table2.png")
    return written


def per_cell_table_header(*extra_columns: str) -> list[str]:
    """Header of a diagnostic table with one line per (task, training seed) and a column per row."""
    columns = ["task", "seed", *(ROWS[row].label for row in ROWS), *extra_columns]
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def end_of_training(entry: dict) -> str:
    """The last logged loss, and how much it fell over the last quarter of the schedule."""
    losses = entry["losses"]
    quarter_left = losses[(3 * len(losses)) // 4 - 1]
    return f"{losses[-1]:.3f} ({100 * (losses[-1] - quarter_left) / quarter_left:+.0f}%)"


def training_loss_lines(cells) -> list[str]:
    """A table of the losses that cells recorded, one row per task and training seed."""
    keys = sorted(
        {
            (task, cell["train_seed"])
            for (task, _), group in cells.items()
            for cell in group
            if "training_losses" in cell
        },
        key=lambda key: (TASKS.index(key[0]), key[1]),
    )
    if not keys:
        return []
    lines = [
        "## Diagnostic: is training over when the schedule ends?",
        "",
        "The last training loss `lerobot-train` logged for each cell's network (for CoDiG, the composed loss "
        "of Eq. 16, on the same noise target as DiT's Eq. 7 loss), and in brackets its change over the last "
        "quarter of the steps, while the cosine schedule takes the learning rate to zero. "
        "LeRobot diffusion's loss is the same noise MSE. From the cell files' `training_losses`.",
        "",
        *per_cell_table_header(),
    ]
    for task, seed in keys:
        values = []
        for row in ROWS:
            cell = cell_at(cells, task, row, seed)
            losses = cell.get("training_losses") if cell else None
            values.append(end_of_training(losses["trained"]) if losses else "—")
        lines.append(f"| {task} | {seed} | " + " | ".join(values) + " |")
    return [*lines, ""]


@dataclass(frozen=True)
class Diagnostic:
    """A table of diagnostic rows beside the rows they explain, one line per (task, training seed)
    that has a diagnostic cell, and Fisher tests of chosen pairs. The diagnostics were chosen after
    the tables showed a gap, so their tests stand on their own, outside the Holm family of Table 1."""

    title: str
    explanation: str
    columns: tuple[str, ...]  # rows, in table order
    comparisons: tuple[tuple[str, str], ...]  # (row, the row it is tested against)

    @property
    def diagnostic_rows(self) -> tuple[str, ...]:
        """The columns in neither of the paper's tables: a (task, seed) with a cell of one gets a line."""
        return tuple(row for row in self.columns if row not in TABLE1_ROWS + TABLE2_ROWS)


PRETRAINING = Diagnostic(
    title="what DiT x2 Pt. gets from its pretraining",
    explanation=(
        "Success (%) per training seed. MM x2 is the motion model DiT x2 Pt. is initialized from (50 motions, "
        "DiT x2's size, no camera), evaluated alone; CoDiG (x2 prior) composes CoDiG's guidance (the tiny DiT, "
        "trained with Eq. 16 on the 10 visual demos) with that same model. DiT x2 is the same network as DiT x2 "
        "Pt. trained on the visual demos from scratch; MM is the tiny prior CoDiG composes with. "
        "Rows `mm_x2` and `codig_px2` of `python -m lerobot_codig.bench run`."
    ),
    columns=("mm", "codig", "mm_x2", "codig_px2", "dit_x2", "dit_x2_pt"),
    # Does CoDiG on the larger prior close DiT x2 Pt.'s lead, does its guidance add to that prior,
    # and is the larger prior alone better than the tiny one?
    comparisons=(
        ("codig_px2", "dit_x2_pt"),
        ("codig_px2", "codig"),
        ("codig_px2", "mm_x2"),
        ("mm_x2", "mm"),
    ),
)

LONGER_TRAINING = Diagnostic(
    title="does the guidance catch up when it trains longer?",
    explanation=(
        "Success (%) per training seed. The 4x rows train their visual stage for four times the steps of every "
        "other row (the cosine schedule stretched to match), on priors of the same recipe as the 1500-step rows' "
        "(the same cached networks, except where a prior was lost and retrained; the notes say which): CoDiG's "
        "guidance beside its frozen 50-motion prior, DiT x2 Pt.'s fine-tuning of its 50-motion x2 prior, and DiT "
        "from scratch. "
        "If DiT x2 Pt.'s lead is the zero-initialized guidance's slower start, CoDiG (4x steps) closes it; "
        "DiT (4x steps) and DiT x2 Pt. (4x steps) say whether the longer schedule helps CoDiG more than its baselines. "
        "Rows `codig_4x`, `dit_4x` and `dit_x2_pt_4x` of `python -m lerobot_codig.bench run`; these cells exceed "
        "the 20-minute CPU budget, which is why they are a diagnostic and not the preset."
    ),
    columns=("mm", "dit", "codig", "dit_x2_pt", "dit_4x", "codig_4x", "dit_x2_pt_4x"),
    comparisons=(
        ("codig_4x", "codig"),
        ("codig_4x", "dit_x2_pt"),
        ("codig_4x", "dit_4x"),
        ("codig_4x", "dit_x2_pt_4x"),
        ("dit_4x", "dit"),
        ("dit_x2_pt_4x", "dit_x2_pt"),
    ),
)


def diagnostic_lines(cells, diagnostic: Diagnostic) -> list[str]:
    """``diagnostic``'s section of RESULTS.md; nothing until one of its diagnostic cells exists."""
    keys = sorted(
        {
            (cell["task"], cell["train_seed"])
            for (_, row), group in cells.items()
            if row in diagnostic.diagnostic_rows
            for cell in group
        },
        key=lambda key: (TASKS.index(key[0]), key[1]),
    )
    if not keys:
        return []
    columns = [ROWS[row].label for row in diagnostic.columns]
    lines = [
        f"## Diagnostic: {diagnostic.title}",
        "",
        diagnostic.explanation,
        "",
        "| task | seed | " + " | ".join(columns) + " |",
        "|" + "---|" * (len(columns) + 2),
    ]
    for task, seed in keys:
        values = []
        for row in diagnostic.columns:
            cell = cell_at(cells, task, row, seed)
            values.append(f"{cell['success_rate']:.0f}" if cell else "—")
        lines.append(f"| {task} | {seed} | " + " | ".join(values) + " |")
    lines.append("")
    tests = []
    for task in dict.fromkeys(task for task, _ in keys):
        for row, other in diagnostic.comparisons:
            ours, baseline = on_shared_seeds(cells, task, row, other)
            if not ours:
                continue
            shared = sorted(cell["train_seed"] for cell in ours)
            (wins_a, n_a), (wins_b, n_b) = pooled_successes(ours), pooled_successes(baseline)
            tests.append(
                f"- {task}: {ROWS[row].label} vs {ROWS[other].label}: {wins_a}/{n_a} vs {wins_b}/{n_b} "
                f"({'seed' if len(shared) == 1 else 'seeds'} {', '.join(map(str, shared))}; Fisher exact p = "
                f"{p_text(fisher_exact_p(wins_a, n_a, wins_b, n_b))}, unadjusted)."
            )
    return [*lines, *tests, ""] if tests else lines


def diffusion_cost_sentence(results: Path) -> str:
    """Why the diffusion row lags the others: its training step's cost, from the committed benchmark."""
    benchmark = results.parent / "benchmarks" / "train_step_tiny_cpu.json"
    if not benchmark.exists():
        return ""
    candidates = json.loads(benchmark.read_text())["candidates"]
    if "diffusion" not in candidates or "codig_dit" not in candidates:
        return ""
    ratio = candidates["diffusion"]["median_ms"] / candidates["codig_dit"]["median_ms"]
    return (
        f" On the CPU its training step costs {ratio:.0f}x the tiny DiT's "
        f"(`{benchmark.relative_to(results.parent.parent)}`), so at the shared number of steps a diffusion cell "
        "takes well over the 20-minute CPU budget, and the sweep runs that row last."
    )


def diagnostic_run_commands(
    cells: dict[tuple[str, str], list[dict]], diagnostics: tuple[Diagnostic, ...]
) -> list[str]:
    """One `bench run` line per set of diagnostic rows run on the same tasks at the same seeds, derived
    from the cell files so the list cannot fall behind them (the diagnostics are not in the sweep)."""
    runs: dict[tuple[tuple[str, ...], str], list[str]] = {}  # (tasks, seeds) -> rows
    for row in dict.fromkeys(row for diagnostic in diagnostics for row in diagnostic.diagnostic_rows):
        tasks_by_seeds: dict[str, list[str]] = {}
        for task in TASKS:
            seeds = ",".join(
                str(seed) for seed in sorted({cell["train_seed"] for cell in cells.get((task, row), [])})
            )
            if seeds:
                tasks_by_seeds.setdefault(seeds, []).append(task)
        for seeds, tasks in tasks_by_seeds.items():
            runs.setdefault((tuple(tasks), seeds), []).append(row)
    return [
        f"python -m lerobot_codig.bench run --scale cpu --rows {','.join(rows)} --tasks {','.join(tasks)} --seeds {seeds}"
        for (tasks, seeds), rows in runs.items()
    ]


def checkpoint_study_lines(results: Path) -> list[str]:
    """The `bench checkpoints` studies: success at intermediate checkpoints, on validation seeds."""
    studies = [json.loads(file.read_text()) for file in sorted((results / "checkpoints").glob("*.json"))]
    if not studies:
        return []
    steps = sorted({int(step) for study in studies for step in study["checkpoints"]})

    def same_network(study: dict) -> str:
        verdicts = {True: "yes", False: "no", None: "—"}
        return " / ".join(
            verdicts[study["training"]["losses"][network]["same_as_cell"]]
            for network in ("trained", "prior")
            if network in study["training"]["losses"]
        )

    lines = [
        "## Diagnostic: success at intermediate checkpoints, on validation seeds",
        "",
        "Success (%) of a row's network retrained with the cell's exact `lerobot-train` command but for "
        "`--save_freq` (`python -m lerobot_codig.bench checkpoints`), at checkpoints along its schedule, on "
        "validation seeds from the demonstration range, never the evaluation seeds above. The learning rate "
        "follows the cosine schedule of the whole run, so an early checkpoint is not a shorter run's end. "
        '"Same losses as the cell" compares the retrain\'s logged losses, value for value, with those the '
        "cell recorded (trained network / prior): yes means it reproduced the cell's networks as far as the "
        "logs can tell (the end-to-end test checks that the final weights are then bitwise the cell's).",
        "",
        "| task | row | seed | validation seeds | "
        + " | ".join(f"step {step}" for step in steps)
        + " | same losses as the cell |",
        "|" + "---|" * (len(steps) + 5),
    ]
    for study in studies:
        values = [
            f"{study['checkpoints'][str(step)]['success_rate']:.0f}"
            if str(step) in study["checkpoints"]
            else "—"
            for step in steps
        ]
        first, last = study["validation_seeds"]
        episodes = next(iter(study["checkpoints"].values()))["episodes"] if study["checkpoints"] else 0
        lines.append(
            f"| {study['task']} | {ROWS[study['row']].label} | {study['train_seed']} | "
            f"{first}-{last} ({episodes} episodes) | " + " | ".join(values) + f" | {same_network(study)} |"
        )
    return [*lines, ""]


def write_report(results: Path, output: Path) -> int:
    cells = load_cells(results)
    every = [cell for group in cells.values() for cell in group]
    commits = sorted({cell["git_commit"][:10] for cell in every})
    machines = sorted(
        {
            f"{cell['machine']['cpu']} ({cell['machine']['cores']} cores, torch {cell['machine']['torch']})"
            for cell in every
        }
    )
    # Cells written before the scale recorded `eval_async_envs` ran with its default (LeRobot's).
    recorded_since = {"eval_async_envs": Scale.eval_async_envs}
    scales = sorted({json.dumps(recorded_since | cell["scale"], sort_keys=True) for cell in every})
    images = plot(cells, results)
    relative = results.relative_to(output.parent) if results.is_relative_to(output.parent) else results
    labels1 = {row: ROWS[row].label for row in TABLE1_ROWS}
    notes_file = results / "notes.md"
    lines = [
        "# Results: the paper's Tables 1 and 2 on MetaWorld, at CPU scale",
        "",
        "Generated by `python -m lerobot_codig.bench report` from the cell files in "
        f"`{relative}/cells/`; do not edit by hand. Success rates in % over 50 evaluation episodes "
        "(seeds 1000-1049, disjoint from the demonstration seeds 0-999) of `lerobot-eval --env.type=metaworld_fast`.",
        "With one training seed a cell shows that seed's rate; with three or more, mean ± standard deviation.",
        "",
        f"Cells: {len(every)} · commits: {', '.join(commits) or '—'} · machines: {'; '.join(machines) or '—'}",
        "",
        "**Scale.** This is far below the paper's: the `tiny` DiT (about 1.3M parameters per network, against "
        "DiT-small ~90M with five ResNet-18 cameras), one 96x96 camera, "
        f"{SCALES['cpu'].steps} training steps at batch {SCALES['cpu'].batch_size} (about 100 epochs of 10 demos, "
        "against 2000 epochs), one training seed to start (the paper: 3 seeds x 50 rollouts), DDIM with 10 steps "
        f"at evaluation, episodes capped at {SCALES['cpu'].episode_length} steps. "
        "The GPU configuration is `--scale gpu` (DiT-S, 20k steps, DDPM 100 steps).",
        "",
        "## Table 1: 10 visual demos per task",
        "",
        *table(cells, TABLE1_ROWS, labels1, PAPER_TABLE1),
        "",
        "DiT x2 has about as many parameters as CoDiG's prior + guidance (2.7M). LeRobot's `diffusion` "
        f"keeps its ResNet-18 trunk (11M), the smallest LeRobot allows, and, like every row, warms its "
        "learning rate up over a tenth of the training steps (the presets' 500 would be a third of the "
        f"CPU run).{diffusion_cost_sentence(results)} "
        "Note that the paper's Table 1 CoDiG column "
        'equals its Table 2 "10(10)" column, i.e. its Table 1 CoDiG prior seems to be trained on the 10 demos\' '
        "motions only; here, as specified, Table 1's CoDiG uses the 50-motion prior (the 10(10) variant is in Table 2).",
        "",
        *verdicts(cells),
        "",
        "Each comparison uses the training seeds both rows have. Where there are several, the test pools their "
        "episodes, treating every episode as independent; it ignores the spread between training seeds, so read "
        'it with the per-seed ordering. The verdict "significant at 5%" uses Holm\'s correction over every '
        'comparison in the list, so that the chance of even one false "significant" stays under 5%; with this '
        "many tests, an unadjusted p just under 0.05 is expected by chance alone.",
        "",
        "## Table 2: scaling the motion-only data (10 visual demos)",
        "",
        *table(cells, TABLE2_ROWS, TABLE2_LABELS, PAPER_TABLE2),
        "",
        "Motion sets contain the visual demos' own motions plus further expert episodes (seeds 0..N-1), as in the "
        'paper\'s 10 (+40) and 10 (+90). "DiT 50 visual" answers how many paired demos the motion data is worth. '
        "The scaling claim itself is tested at its two ends, CoDiG 10(100) against 10(10), in the list of "
        "comparisons under Table 1 (and within its Holm correction).",
        "",
    ]
    for image in images:
        lines += [f"![{image}]({relative}/{image})", ""]
    lines += diagnostic_lines(cells, PRETRAINING)
    lines += diagnostic_lines(cells, LONGER_TRAINING)
    lines += training_loss_lines(cells)
    fits = sorted((results / "open_loop").glob("*.json"))
    if fits:
        lines += [
            "## Diagnostic: open-loop fit to the training actions",
            "",
            "Normalized-action MSE of sampled chunks against the demonstrated actions on frames of the 10 "
            "training demos (`python -m lerobot_codig.bench fit`), against predicting the mean action. A weak signal "
            "here: the scripted experts' actions are saturated (mostly ±1) and switch often, so a chunk that "
            "switches a step early scores badly yet succeeds (door-close).",
            "",
            *per_cell_table_header("predict-the-mean"),
        ]
        for file in fits:
            fit = json.loads(file.read_text())
            values = [
                f"{fit['rows'][row]['normalized_mse']:.3f}" if row in fit["rows"] else "—" for row in ROWS
            ]
            baseline = next(iter(fit["rows"].values()))["mean_baseline_mse"] if fit["rows"] else float("nan")
            lines.append(
                f"| {fit['task']} | {fit['train_seed']} | " + " | ".join(values) + f" | {baseline:.3f} |"
            )
        lines.append("")
    studies = sorted((results / "guidance_scale").glob("*.json"))
    if studies:
        weights = sorted({float(w) for file in studies for w in json.loads(file.read_text())["scales"]})
        lines += [
            "## Diagnostic: guidance scale w (Eq. 14) on validation seeds",
            "",
            "Success (%) of a trained CoDiG cell with its guidance term scaled by w "
            "(`python -m lerobot_codig.bench guidance-scale`), on validation seeds from the demonstration range, "
            "never the evaluation seeds above. w = 1 is the paper's composition; w = 0 samples the frozen prior "
            "alone (bitwise, tested), i.e. the MM policy on these seeds.",
            "",
            "| task | row | seed | validation seeds | " + " | ".join(f"w={w:g}" for w in weights) + " |",
            "|" + "---|" * (len(weights) + 4),
        ]
        for file in studies:
            study = json.loads(file.read_text())
            values = [
                f"{study['scales'][f'{w:g}']['success_rate']:.0f}" if f"{w:g}" in study["scales"] else "—"
                for w in weights
            ]
            first, last = study["validation_seeds"]
            episodes = next(iter(study["scales"].values()))["episodes"] if study["scales"] else 0
            lines.append(
                f"| {study['task']} | {ROWS[study['row']].label} | {study['train_seed']} | "
                f"{first}-{last} ({episodes} episodes) | " + " | ".join(values) + " |"
            )
        lines.append("")
    lines += checkpoint_study_lines(results)
    if notes_file.exists():
        lines += ["## Findings", "", notes_file.read_text().strip(), ""]
    lines += [
        "## Regenerate",
        "",
        "```bash",
        "bash scripts/bench_sweep.sh                              # every cell, in the order used here; resumes",
        "python -m lerobot_codig.bench run --scale cpu            # resumes: skips cells whose JSON exists",
        "python -m lerobot_codig.bench run --scale cpu --seeds 2,3 # more training seeds",
        "python -m lerobot_codig.bench guidance-scale --task door-close-v3   # diagnostic, validation seeds",
        "python -m lerobot_codig.bench fit --task door-close-v3              # diagnostic, training frames",
        "python -m lerobot_codig.bench checkpoints --task door-close-v3 --row codig_4x --seed 3  # diagnostic",
        *diagnostic_run_commands(cells, (PRETRAINING, LONGER_TRAINING)),
        "python -m lerobot_codig.bench report",
        "```",
        "",
        "Each cell file records its exact `lerobot-train` / `lerobot-eval` commands, git commit and machine;",
        "under `reused_artifacts`, the commands that made the cached demos and priors it reused (added to",
        "cells written before that field by `python -m lerobot_codig.bench artifacts`, which says so).",
        f"Scales used: {'; '.join(scales) or '—'}",
        "",
    ]
    output.write_text("\n".join(lines))
    print(f"wrote {output} ({len(every)} cells) and {', '.join(images) or 'no plots'}")
    return 0
