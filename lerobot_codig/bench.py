"""The paper's Tables 1 and 2 on MetaWorld, cell by cell, through lerobot-train and lerobot-eval.

A *cell* is (task, row, training seed). Running one:

1. collects the demonstrations it needs with ``codig-collect-metaworld`` (scripted expert, seeds
   0..N-1, successful episodes only). Motion sets contain the visual demos' own motions plus
   further ones, as in the paper, where "10 (+40)" motions are the 10 visual demos' motions and 40
   more;
2. trains the motion prior(s) it needs (cached, shared between cells of the same task and seed);
3. trains the row's policy with ``lerobot-train``;
4. evaluates with ``lerobot-eval --env.type=metaworld_fast`` on the held-out seeds 1000..1049;
5. writes ``<results>/cells/<task>__<row>__seed<k>.json``: task, row, seeds, data counts,
   training steps, success rate, episodes, wall times, git commit, machine, the exact commands,
   and, for each cached dataset or prior it reused, the command that made it.

Cells whose JSON exists are skipped, so an interrupted sweep resumes where it stopped.
``python -m lerobot_codig.bench report`` turns the JSON files into RESULTS.md and plots.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lerobot_codig.data.collect_metaworld import EVAL_SEED_START
from lerobot_codig.stages import bin_path, last_checkpoint, lerobot_train_command, stage_environment

TASKS = (
    "box-close-v3",
    "door-open-v3",
    "door-close-v3",
    "basketball-v3",
    "drawer-open-v3",
    "drawer-close-v3",
)


@dataclass(frozen=True)
class Scale:
    """Training and evaluation sizes. ``cpu`` fits one cell in about 20 minutes on 2 cores."""

    preset: str
    steps: int  # for every trained row (same for all, as the paper's protocol requires)
    motion_steps: int  # for the motion priors (cheap: no vision)
    batch_size: int
    eval_episodes: int = 50
    eval_batch_size: int = 10
    # LeRobot's default: each env of a batch steps in its own worker process.
    eval_async_envs: bool = True
    episode_length: int = 200
    image_size: int = 96
    # The sampler at evaluation, the same for every row (LeRobot's diffusion has the same options).
    eval_sampler: tuple[str, ...] = (
        "--policy.noise_scheduler_type=DDIM",
        "--policy.num_inference_steps=10",
        "--policy.clip_sample=true",
    )
    # DiT x2: a DiT with about as many parameters as CoDiG's prior + guidance (2.70M on `tiny`).
    dit_x2_overrides: tuple[str, ...] = ("--policy.dit_hidden_dim=184",)
    # LeRobot diffusion: the smallest UNet; its ResNet-18 trunk (11M) cannot be shrunk.
    diffusion_overrides: tuple[str, ...] = ("--policy.down_dims=[32,64,128]",)


SCALES = {
    # A few steps and episodes: checks that every stage of a cell runs (seconds, not a result).
    "smoke": Scale(
        preset="tiny",
        steps=4,
        motion_steps=4,
        batch_size=8,
        eval_episodes=2,
        eval_batch_size=2,
        # Starting the env workers (each imports LeRobot and MuJoCo) takes longer than two short
        # episodes; the batch of two still goes through the vector env in one process.
        eval_async_envs=False,
        episode_length=16,
        image_size=32,
    ),
    "cpu": Scale(preset="tiny", steps=1500, motion_steps=1500, batch_size=64),
    "gpu": Scale(
        preset="small",
        steps=20000,
        motion_steps=20000,
        batch_size=64,
        eval_batch_size=25,
        eval_sampler=(
            "--policy.noise_scheduler_type=DDPM",
            "--policy.num_inference_steps=100",
            "--policy.clip_sample=true",
        ),
        dit_x2_overrides=("--policy.dit_preset=base",),
        diffusion_overrides=("--policy.down_dims=[256,512,1024]",),
    ),
}


@dataclass(frozen=True)
class Row:
    label: str
    policy_type: str
    visual_demos: int = 0
    motion_demos: int = 0
    size: str = "base"  # "base" or "x2"
    pretrain: bool = False  # DiT x2 Pt.: init_from a motion model of the same size
    prior_size: str | None = None  # the motion prior's size, where it differs from the trained network's
    # A diagnostic's longer schedule: the row's own network trains this many times the scale's steps
    # (its prior, if any, is the shared one, trained for the usual number).
    steps_factor: int = 1

    def __post_init__(self):
        if self.steps_factor != 1 and self.policy_type == "codig_motion":
            raise ValueError(
                f"Row {self.label!r}: steps_factor={self.steps_factor} on a codig_motion row would retrain the "
                "prior that other rows share; set it on the visual row that composes with or starts from it"
            )

    def training_steps(self, scale: Scale) -> int:
        """How many steps ``lerobot-train`` runs for the network this row trains (for MM, its prior)."""
        if self.policy_type == "codig_motion":
            return scale.motion_steps
        return scale.steps * self.steps_factor

    @property
    def prior_network_size(self) -> str:
        """The size of the motion model this row trains (MM) or composes with / starts from."""
        return self.prior_size or self.size

    @property
    def uses_prior(self) -> bool:
        """A visual row that needs a trained motion prior (to compose with, or to start from)."""
        return self.policy_type == "codig_guidance" or self.pretrain


ROWS: dict[str, Row] = {
    "dit": Row("DiT", "codig_dit", visual_demos=10),
    "dit_x2": Row("DiT x2", "codig_dit", visual_demos=10, size="x2"),
    "codig": Row("CoDiG", "codig_guidance", visual_demos=10, motion_demos=50),
    "mm": Row("MM", "codig_motion", motion_demos=50),
    "diffusion": Row("LeRobot diffusion", "diffusion", visual_demos=10),
    "codig_m10": Row("CoDiG 10(10)", "codig_guidance", visual_demos=10, motion_demos=10),
    "codig_m100": Row("CoDiG 10(100)", "codig_guidance", visual_demos=10, motion_demos=100),
    "dit_x2_pt": Row("DiT x2 Pt.", "codig_dit", visual_demos=10, motion_demos=50, size="x2", pretrain=True),
    "dit_v50": Row("DiT (50 visual)", "codig_dit", visual_demos=50),
    # Diagnostic, in no table of the paper: the motion model DiT x2 Pt. starts from, evaluated alone,
    # to tell what its fine-tuning on the visual demos adds to a larger prior.
    "mm_x2": Row("MM x2", "codig_motion", motion_demos=50, size="x2"),
    # Diagnostic: CoDiG's tiny guidance composed with that same larger prior, to tell whether DiT x2
    # Pt.'s lead over CoDiG comes from its larger prior or from fine-tuning the whole network.
    "codig_px2": Row("CoDiG (x2 prior)", "codig_guidance", visual_demos=10, motion_demos=50, prior_size="x2"),
    # Diagnostic: CoDiG's and DiT x2 Pt.'s visual stage trained for four times the steps, on the same
    # priors, to tell whether DiT x2 Pt.'s lead on door-open is the zero-initialized guidance's slower
    # start (it would close) or a limit of training a guidance beside a frozen prior (it would not);
    # and DiT for as long, so that CoDiG's longer guidance is also set against Table 1's baseline.
    "codig_4x": Row("CoDiG (4x steps)", "codig_guidance", visual_demos=10, motion_demos=50, steps_factor=4),
    "dit_4x": Row("DiT (4x steps)", "codig_dit", visual_demos=10, steps_factor=4),
    "dit_x2_pt_4x": Row(
        "DiT x2 Pt. (4x steps)",
        "codig_dit",
        visual_demos=10,
        motion_demos=50,
        size="x2",
        pretrain=True,
        steps_factor=4,
    ),
}
TABLE1_ROWS = ("dit", "dit_x2", "codig", "mm", "diffusion")
TABLE2_ROWS = ("codig_m10", "codig", "codig_m100", "mm", "dit_x2_pt", "dit_v50")


def git_commit() -> str:
    """HEAD of the checkout this module runs from, marked when tracked files differ from it."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True, cwd=here
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            cwd=here,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{head} (working tree modified)" if dirty else head


def machine() -> dict:
    cpu = platform.processor()
    with contextlib.suppress(OSError, StopIteration):
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    import torch

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


@dataclass
class CellRunner:
    work: Path
    results: Path
    scale: Scale
    device: str = "cpu"
    commands: list[str] = field(default_factory=list)
    # The code this runner runs: read when it starts, so moving the checkout on during a long
    # sweep cannot relabel the cells it still writes.
    commit: str = field(default_factory=git_commit)

    def run(self, command: list[str], log: Path) -> float:
        log.parent.mkdir(parents=True, exist_ok=True)
        record = command_record(log)
        record.unlink(missing_ok=True)  # a failed rerun must not leave the last success's command
        self.commands.append(" ".join(command))
        print(f"    $ {' '.join(command)}", flush=True)
        started = time.time()
        with open(log, "w") as handle:
            process = subprocess.run(
                command, stdout=handle, stderr=subprocess.STDOUT, env=stage_environment()
            )
        if process.returncode != 0:
            raise RuntimeError(
                f"failed ({process.returncode}): {' '.join(command)}\n{log.read_text()[-3000:]}"
            )
        record.write_text(" ".join(command) + "\n")
        return time.time() - started

    def check_cached(self, command: list[str], log: Path, artifact: Path) -> None:
        """Refuse a cached artifact that another command made (other options, an older runner):
        reusing it would mix two protocols in one table without a trace."""
        record = command_record(log)
        if record.exists() and not same_command(recorded := record.read_text().strip(), " ".join(command)):
            raise RuntimeError(
                f"{artifact} is cached, but it was made by\n  {recorded}\n(recorded in {record}), "
                f"while this cell would make it with\n  {' '.join(command)}\n"
                f"Delete {artifact} and {record} to rebuild it, or pass another --work."
            )

    # --- artifacts shared between cells ---------------------------------------------------------
    def dataset(self, task: str, mode: str, episodes: int) -> Path:
        root = dataset_dir(self.work, task, mode, episodes)
        command = [
            bin_path("codig-collect-metaworld"),
            f"--task={task}",
            f"--mode={mode}",
            f"--episodes={episodes}",
            "--seed-start=0",
            f"--image-size={self.scale.image_size}",
            "--only-successful",
            f"--root={root}",
            f"--repo-id=local/{task}_{mode}{episodes}",
            "--overwrite",
            "--quiet",
        ]
        log = collect_log(self.work, task, mode, episodes)
        if (root / "meta" / "info.json").exists():
            self.check_cached(command, log, root)
        else:
            self.run(command, log)
        return root

    def train(
        self,
        policy_type: str,
        dataset: Path,
        output: Path,
        seed: int,
        steps: int,
        extra: list[str],
        save_freq: int | None = None,
    ) -> Path:
        final = last_checkpoint(output)
        command = lerobot_train_command(
            policy_type,
            dataset,
            output,
            steps=steps,
            batch_size=self.scale.batch_size,
            log_freq=log_every(steps),
            seed=seed,
            device=self.device,
            extra=extra,
            save_freq=save_freq,
        )
        if (final / "model.safetensors").exists():
            self.check_cached(command, training_log(output), output)
        else:
            shutil.rmtree(output, ignore_errors=True)
            self.run(command, training_log(output))
        return final

    def schedule_options(self, steps: int) -> list[str]:
        # Every row, LeRobot's diffusion included, gets the same learning-rate schedule: the cosine
        # preset (decaying over the run's ``steps``) warmed up over a tenth of them, at most the
        # presets' default of 500, which would be a third of the CPU scale's 1500 steps.
        return [f"--policy.scheduler_warmup_steps={min(500, steps // 10)}"]

    def codig_options(self, steps: int) -> list[str]:
        size = self.scale.image_size
        return [
            f"--policy.dit_preset={self.scale.preset}",
            f"--policy.image_size=[{size},{size}]",
            *self.schedule_options(steps),
        ]

    def row_options(self, row: Row) -> list[str]:
        """A trained row's `lerobot-train` options, except the paths to its motion prior."""
        steps = row.training_steps(self.scale)
        if row.policy_type == "diffusion":
            # Offline (no pretrained ResNet download); the chunking of the codig_* defaults.
            return [
                "--policy.pretrained_backbone_weights=null",
                "--policy.use_group_norm=true",
                "--policy.horizon=16",
                "--policy.n_action_steps=8",
                *self.schedule_options(steps),
                *self.scale.diffusion_overrides,
            ]
        return self.codig_options(steps) + (list(self.scale.dit_x2_overrides) if row.size == "x2" else [])

    def prior(self, task: str, motions: int, seed: int, size: str) -> Path:
        dataset = self.dataset(task, "motion", motions)
        extra = self.codig_options(self.scale.motion_steps)
        extra += list(self.scale.dit_x2_overrides) if size == "x2" else []
        return self.train(
            "codig_motion",
            dataset,
            prior_dir(self.work, task, seed, motions, size),
            seed,
            self.scale.motion_steps,
            extra,
        )

    def evaluate(
        self, checkpoint: Path, task: str, seed_start: int, episodes: int, extra: list[str], eval_dir: Path
    ) -> dict:
        """``lerobot-eval`` on ``episodes`` episodes from env seed ``seed_start``; returns its eval_info.json."""
        shutil.rmtree(eval_dir, ignore_errors=True)
        self.run(
            [
                bin_path("lerobot-eval"),
                f"--policy.path={checkpoint}",
                "--env.type=metaworld_fast",
                f"--env.task={task}",
                f"--env.image_size={self.scale.image_size}",
                f"--env.episode_length={self.scale.episode_length}",
                f"--eval.n_episodes={episodes}",
                f"--eval.batch_size={min(self.scale.eval_batch_size, episodes)}",
                # Only where it differs from LeRobot's default, so the cpu cells' commands stay as they were.
                *([] if self.scale.eval_async_envs else ["--eval.use_async_envs=false"]),
                f"--seed={seed_start}",
                f"--policy.device={self.device}",
                *self.scale.eval_sampler,
                *extra,
                f"--output_dir={eval_dir}",
            ],
            eval_dir.parent / f"{eval_dir.name}.log",
        )
        return json.loads((eval_dir / "eval_info.json").read_text())

    def visual_training_inputs(self, task: str, row: Row, seed: int) -> tuple[Path, list[str]]:
        """A visual row's demos and `lerobot-train` options, collecting and training what they
        need (its motion prior, if any): one definition for the cell and the checkpoint study."""
        visual = self.dataset(task, "visual", row.visual_demos)
        extra = self.row_options(row)
        if row.uses_prior:
            option = "motion_prior_path" if row.policy_type == "codig_guidance" else "init_from"
            prior = self.prior(task, row.motion_demos, seed, row.prior_network_size)
            extra.append(f"--policy.{option}={prior}")
        return visual, extra

    # --- one cell ----------------------------------------------------------------------------
    def cell(self, task: str, row_name: str, seed: int) -> dict:
        row = ROWS[row_name]
        self.commands = []
        started = time.time()
        run_dir = cell_run_dir(self.work, task, seed, row_name)
        if row.policy_type == "codig_motion":
            checkpoint = self.prior(task, row.motion_demos, seed, row.prior_network_size)
        else:
            visual, extra = self.visual_training_inputs(task, row, seed)
            steps = row.training_steps(self.scale)
            checkpoint = self.train(row.policy_type, visual, run_dir / "train", seed, steps, extra)
        trained = time.time()

        info = self.evaluate(
            checkpoint, task, EVAL_SEED_START, self.scale.eval_episodes, [], run_dir / "eval"
        )
        overall = info["overall"]
        params = json.loads((checkpoint / "config.json").read_text())
        return {
            "task": task,
            "row": row_name,
            "label": row.label,
            "train_seed": seed,
            "policy_type": row.policy_type,
            "visual_demos": row.visual_demos,
            "motion_demos": row.motion_demos,
            "demo_seeds": "0..N-1 (successful expert episodes only)",
            "eval_seeds": [EVAL_SEED_START, EVAL_SEED_START + self.scale.eval_episodes - 1],
            "training_steps": row.training_steps(self.scale),
            "scale": asdict(self.scale),
            "success_rate": overall["pc_success"],
            "episodes": overall["n_episodes"],
            "per_episode_success": info["per_task"][0]["metrics"]["successes"]
            if info.get("per_task")
            else None,
            "training_losses": training_losses(self.work, task, seed, row_name, self.scale),
            "train_wall_s": round(trained - started, 1),
            "eval_wall_s": round(time.time() - trained, 1),
            "policy_config": {
                k: params.get(k)
                for k in (
                    "type",
                    "dit_preset",
                    "dit_hidden_dim",
                    "down_dims",
                    "motion_prior_path",
                    "init_from",
                )
            },
            "git_commit": self.commit,
            "machine": machine(),
            "commands": self.commands,
            "reused_artifacts": reused_artifacts(
                self.work, self.results, task, row_name, seed, self.commands
            ),
        }


def log_every(steps: int) -> int:
    """`lerobot-train --log_freq`: twenty loss values per run."""
    return max(steps // 20, 1)


def training_log(output: Path) -> Path:
    """Where `CellRunner.train` writes the `lerobot-train` log of a run in ``output``."""
    return output.parent / f"{output.name}.log"


def logged_losses(checkpoint: Path) -> list[float]:
    """The training losses `lerobot-train` logged for ``checkpoint``, in step order (one every
    `log_every(steps)` steps), read from the log that `CellRunner.train` wrote next to its run."""
    log = training_log(checkpoint.parents[2])  # <output>/checkpoints/last/pretrained_model
    if not log.exists():
        return []
    return [float(loss) for loss in re.findall(r"\bstep:\S+\s.*?\bloss:([-+0-9.eE]+)", log.read_text())]


def training_losses(
    work: Path, task: str, seed: int, row_name: str, scale: Scale, trained_output: Path | None = None
) -> dict:
    """Is a row still learning when its schedule ends? The losses logged for the network a cell
    trained (``trained``; for MM, its prior) and for the motion prior it composes with or starts
    from (``prior``). ``trained_output``: a retrain of the cell's network elsewhere (the checkpoint
    study's), instead of the cell's own run."""
    row = ROWS[row_name]

    def run_losses(output: Path, steps: int) -> dict:
        checkpoint = last_checkpoint(output)
        return {"steps": steps, "log_every_steps": log_every(steps), "losses": logged_losses(checkpoint)}

    prior = prior_dir(work, task, seed, row.motion_demos, row.prior_network_size)
    if row.policy_type == "codig_motion":
        return {"trained": run_losses(prior, row.training_steps(scale))}
    trained = trained_output or cell_run_dir(work, task, seed, row_name) / "train"
    losses = {"trained": run_losses(trained, row.training_steps(scale))}
    if row.uses_prior:
        losses["prior"] = run_losses(prior, scale.motion_steps)
    return losses


def backfill_cells(args: argparse.Namespace, key: str, what: str, compute) -> int:
    """Give cell files written before cells recorded ``key`` the value ``compute(name, cell)``
    returns (None: left as it is), marked with ``<key>_added_by`` (this command and commit);
    ``--again`` redoes what this command added before, never what a cell recorded itself."""
    added = 0
    commit = git_commit()  # before this command modifies the (tracked) cell files
    for path in sorted((args.results / "cells").glob("*.json")):
        cell = json.loads(path.read_text())
        if key in cell and (f"{key}_added_by" not in cell or not args.again):
            continue
        value = compute(path.name, cell)
        if value is None:
            continue
        cell[key] = value
        cell[f"{key}_added_by"] = {"command": args.command_line, "git_commit": commit}
        write_json_atomically(path, cell)
        added += 1
    print(f"added {what} to {added} cell file(s)")
    return 0


def add_training_losses(args: argparse.Namespace) -> int:
    """The losses from the training logs that are still in ``--work``."""

    def losses(name: str, cell: dict) -> dict | None:
        found = training_losses(args.work, cell["task"], cell["train_seed"], cell["row"], SCALES[args.scale])
        if not all(len(e["losses"]) == e["steps"] // e["log_every_steps"] for e in found.values()):
            print(f"{name}: no complete training log under {args.work}; left as it is")
            return None
        return found

    return backfill_cells(args, "training_losses", "training losses", losses)


def command_record(log: Path) -> Path:
    """Where `CellRunner.run` keeps the command that wrote ``log``, beside it: a later cell that
    finds the artifact cached records how it was made."""
    return log.with_suffix(".command")


def same_command(recorded: str, command: str) -> bool:
    """Equal up to the executable's directory (each worktree runs its own venv's entry points)."""

    def without_directory(line: str) -> str:
        executable, _, arguments = line.partition(" ")
        return f"{Path(executable).name} {arguments}"

    return without_directory(recorded) == without_directory(command)


def needed_artifacts(work: Path, task: str, row_name: str, seed: int) -> list[tuple[Path, str, Path]]:
    """The shared artifacts a cell uses, each with the option that names it in the command that
    makes it and that command's log: the visual demos it trains on, the motion demos and prior."""
    row = ROWS[row_name]
    uses_prior = row.policy_type == "codig_motion" or row.uses_prior
    demos = [] if row.policy_type == "codig_motion" else [("visual", row.visual_demos)]
    demos += [("motion", row.motion_demos)] if uses_prior else []
    artifacts = [(dataset_dir(work, task, m, n), "--root", collect_log(work, task, m, n)) for m, n in demos]
    if uses_prior:
        prior = prior_dir(work, task, seed, row.motion_demos, row.prior_network_size)
        artifacts.append((prior, "--output_dir", training_log(prior)))
    return artifacts


def reused_artifacts(
    work: Path,
    results: Path,
    task: str,
    row_name: str,
    seed: int,
    commands: list[str],
    cell_files_first: bool = False,
) -> list[dict]:
    """How each shared artifact that a cell used but did not make (``commands`` are its own) was
    made: the command recorded beside it, else the cell files that record the command.

    ``cell_files_first`` reverses that order, for cells written before artifacts had a record:
    the record describes the artifact as it is now, which a later cell may have rebuilt, while
    the cell files hold every command that ever made it (more than one, if a rebuild differed)."""
    entries = []
    for artifact, option, log in needed_artifacts(work, task, row_name, seed):
        token = f"{option}={artifact}"
        if any(token in command.split() for command in commands):
            continue
        record = command_record(log)
        from_record = (
            {
                "artifact": str(artifact),
                "commands": [record.read_text().strip()],
                "recorded_in": [str(record)],
            }
            if record.exists()
            else None
        )
        if from_record is not None and not cell_files_first:
            entries.append(from_record)
            continue
        found: list[str] = []
        recorded_in = []
        for path in sorted((results / "cells").glob("*.json")):
            made_by = [c for c in json.loads(path.read_text()).get("commands", []) if token in c.split()]
            if made_by:
                recorded_in.append(path.name)
                found += [c for c in made_by if not any(same_command(c, f) for f in found)]
        if not found and from_record is not None:
            entries.append(from_record)
            continue
        entries.append({"artifact": str(artifact), "commands": found, "recorded_in": recorded_in})
    return entries


def add_reused_artifacts(args: argparse.Namespace) -> int:
    """The commands that made a cell's reused data and priors, from the other cell files (else
    from the record beside the artifact)."""
    work = args.work.resolve()  # the cells' commands name absolute paths

    def reused(name: str, cell: dict) -> list[dict]:
        entries = reused_artifacts(
            work,
            args.results,
            cell["task"],
            cell["row"],
            cell["train_seed"],
            cell["commands"],
            cell_files_first=True,
        )
        for entry in entries:
            if len(entry["commands"]) != 1:
                print(f"{name}: {len(entry['commands'])} commands found for {entry['artifact']}")
        return entries

    return backfill_cells(args, "reused_artifacts", "the reused artifacts' commands", reused)


def write_json_atomically(target: Path, data: dict) -> None:
    """A result file is either complete or absent, even if the process dies mid-write."""
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_suffix(".tmp")
    temporary.write_text(json.dumps(data, indent=2))
    temporary.rename(target)


def dataset_dir(work: Path, task: str, mode: str, episodes: int) -> Path:
    """A demonstration set (``mode`` visual or motion); cached and shared by every cell that needs it."""
    return work / "data" / task / f"{mode}{episodes}"


def collect_log(work: Path, task: str, mode: str, episodes: int) -> Path:
    return work / "logs" / f"collect_{task}_{mode}{episodes}.log"


def prior_dir(work: Path, task: str, seed: int, motions: int, size: str) -> Path:
    """A motion prior's training run; cached and shared by every cell of the task and seed that needs it."""
    return work / "priors" / task / f"seed{seed}" / f"motion{motions}{'_x2' if size == 'x2' else ''}"


def cell_run_dir(work: Path, task: str, seed: int, row: str) -> Path:
    """A cell's training run (``train/``) and evaluation (``eval/``)."""
    return work / "runs" / task / f"seed{seed}" / row


def cell_file(results: Path, task: str, row: str, seed: int) -> Path:
    return results / "cells" / f"{task}__{row}__seed{seed}.json"


def run_sweep(args: argparse.Namespace) -> int:
    scale = SCALES[args.scale]
    runner = CellRunner(
        work=args.work.resolve(), results=args.results.resolve(), scale=scale, device=args.device
    )
    cells = [(task, row, seed) for seed in args.seeds for task in args.tasks for row in args.rows]
    todo = [cell for cell in cells if not cell_file(runner.results, *cell).exists()]
    print(f"{len(cells) - len(todo)}/{len(cells)} cells done; running {len(todo)}", flush=True)
    for index, (task, row, seed) in enumerate(todo, start=1):
        print(f"[{index}/{len(todo)}] {task} / {row} / seed {seed}", flush=True)
        try:
            result = runner.cell(task, row, seed)
        except RuntimeError as error:
            print(f"    cell failed: {error}", flush=True)
            if args.stop_on_error:
                return 1
            continue
        write_json_atomically(cell_file(runner.results, task, row, seed), result)
        print(
            f"    success {result['success_rate']:.1f}% over {result['episodes']} episodes "
            f"(train {result['train_wall_s']:.0f} s, eval {result['eval_wall_s']:.0f} s)",
            flush=True,
        )
    return 0


# Validation seeds for choices made after training (the guidance scale): inside the demonstration
# range 0..999, above every demo set's seeds (0..N-1 plus failed attempts, well under 200), and never
# the evaluation seeds 1000-1049 the tables report.
VALIDATION_SEEDS = range(500, EVAL_SEED_START)


def validation_seed_range(args: argparse.Namespace, scale: Scale) -> list[int]:
    """[first, last] env seed of ``--episodes`` episodes from ``--seed-start`` (lerobot-eval seeds
    whole batches), refused unless every one is a validation seed."""
    last_seed = args.seed_start + -(-args.episodes // scale.eval_batch_size) * scale.eval_batch_size - 1
    if args.seed_start < VALIDATION_SEEDS.start or last_seed >= VALIDATION_SEEDS.stop:
        raise SystemExit(
            f"--seed-start={args.seed_start} with {args.episodes} episodes uses seeds up to {last_seed}; "
            f"validation seeds must lie in [{VALIDATION_SEEDS.start}, {VALIDATION_SEEDS.stop}) so that "
            "they are neither demonstration nor evaluation seeds"
        )
    return [args.seed_start, last_seed]


def validation_record(info: dict, runner: CellRunner, started: float, command_line: str, commit: str) -> dict:
    """One `lerobot-eval` on validation seeds (its eval_info.json ``info``), as a study records it."""
    return {
        "success_rate": info["overall"]["pc_success"],
        "episodes": info["overall"]["n_episodes"],
        "per_episode_success": info["per_task"][0]["metrics"]["successes"] if info.get("per_task") else None,
        "eval_wall_s": round(time.time() - started, 1),
        "commands": runner.commands,
        "command": command_line,
        "git_commit": commit,
        "machine": machine(),
    }


def guidance_scale_study(args: argparse.Namespace) -> int:
    """Success of a trained CoDiG cell against the guidance scale w of Eq. 14, on validation seeds.

    w = 1 is the paper's composition (Bayes' rule); w = 0 samples the frozen prior alone (the MM
    row's policy); w between them weakens a guidance model that may push the prior's samples off
    the states it knows. Resumable: scales already in the result file are skipped.
    """
    scale = SCALES[args.scale]
    runner = CellRunner(
        work=args.work.resolve(), results=args.results.resolve(), scale=scale, device=args.device
    )
    row = ROWS[args.row]
    if row.policy_type != "codig_guidance":
        raise SystemExit(
            f"--row={args.row} is a {row.policy_type} row; the guidance scale exists only for "
            f"codig_guidance rows: {[name for name, r in ROWS.items() if r.policy_type == 'codig_guidance']}"
        )
    seeds = validation_seed_range(args, scale)
    run_dir = cell_run_dir(runner.work, args.task, args.seed, args.row)
    checkpoint = last_checkpoint(run_dir / "train")
    if not (checkpoint / "model.safetensors").exists():
        raise SystemExit(
            f"no trained {args.row} checkpoint for {args.task} seed {args.seed} at {checkpoint}; train it "
            f"first: python -m lerobot_codig.bench run --tasks {args.task} --rows {args.row} --seeds {args.seed}"
        )
    target = runner.results / "guidance_scale" / f"{args.task}__{args.row}__seed{args.seed}.json"
    study = (
        json.loads(target.read_text())
        if target.exists()
        else {
            "task": args.task,
            "row": args.row,
            "train_seed": args.seed,
            "checkpoint": str(checkpoint),
            "scales": {},
        }
    )
    if study.get("validation_seeds", seeds) != seeds:
        raise SystemExit(
            f"{target} was measured on seeds {study['validation_seeds']}, not {seeds}; "
            "use the same --seed-start/--episodes or move the file away"
        )
    study["validation_seeds"] = seeds
    for w in args.scales:
        key = f"{w:g}"
        if key in study["scales"]:
            print(f"w={key}: done ({study['scales'][key]['success_rate']:.1f}%)", flush=True)
            continue
        runner.commands = []
        started = time.time()
        info = runner.evaluate(
            checkpoint,
            args.task,
            args.seed_start,
            args.episodes,
            [f"--policy.guidance_scale={w}"],
            runner.work / "guidance_scale" / args.task / f"seed{args.seed}" / args.row / f"w{key}",
        )
        # Per value, the command too: a study filled by several invocations (say --scales 1, then
        # 0,0.5) keeps only the latest in the top-level "command".
        study["scales"][key] = {
            "guidance_scale": w,
            **validation_record(info, runner, started, args.command_line, git_commit()),
        }
        study["command"] = args.command_line
        write_json_atomically(target, study)
        print(
            f"w={key}: {study['scales'][key]['success_rate']:.1f}% over {study['scales'][key]['episodes']} "
            f"validation episodes",
            flush=True,
        )
    return 0


def checkpoint_study(args: argparse.Namespace) -> int:
    """Success of a visual row at intermediate checkpoints of its schedule, on validation seeds.

    Retrains the cell's network with the cell's exact `lerobot-train` command, except for its output
    folder and ``--save_freq`` (the cells keep only their final checkpoint), so that a cell whose
    success falls as it trains longer can be told apart from one that never got there. The study
    records whether the retrain logged the cell's losses, value for value, i.e. reproduced its network.
    Resumable: training is cached like a cell's, and checkpoints already evaluated are skipped.
    """
    from lerobot.common.train_utils import get_step_checkpoint_dir

    scale = SCALES[args.scale]
    runner = CellRunner(
        work=args.work.resolve(), results=args.results.resolve(), scale=scale, device=args.device
    )
    row = ROWS[args.row]
    if row.policy_type == "codig_motion":
        raise SystemExit(
            f"--row={args.row} trains the shared motion prior, which the study would not retrain; choose a "
            f"visual row: {[name for name, r in ROWS.items() if r.policy_type != 'codig_motion']}"
        )
    steps = row.training_steps(scale)
    every = args.every or steps // 4
    if not 0 < every < steps or steps % every:
        raise SystemExit(
            f"--every={every}: the {args.row} row trains {steps} steps at --scale={args.scale}; pass a "
            f"divisor of {steps} below it (e.g. --every={steps // 4}), so that the last checkpoint is the cell's"
        )
    seeds = validation_seed_range(args, scale)
    target = runner.results / "checkpoints" / f"{args.task}__{args.row}__seed{args.seed}.json"
    study = json.loads(target.read_text()) if target.exists() else {}
    if study and (study["validation_seeds"], study["every_steps"]) != (seeds, every):
        raise SystemExit(
            f"{target} was measured every {study['every_steps']} steps on seeds {study['validation_seeds']}, "
            f"not every {every} on {seeds}; use the same --every/--seed-start/--episodes or move the file away"
        )
    output = runner.work / "checkpoints" / args.task / f"seed{args.seed}" / args.row
    started = time.time()
    visual, extra = runner.visual_training_inputs(args.task, row, args.seed)
    runner.train(row.policy_type, visual, output / "train", args.seed, steps, extra, save_freq=every)
    cell = cell_file(runner.results, args.task, args.row, args.seed)
    recorded = json.loads(cell.read_text()).get("training_losses", {}) if cell.exists() else {}
    losses = {}
    for network, found in training_losses(
        runner.work, args.task, args.seed, args.row, scale, trained_output=output / "train"
    ).items():
        cell_losses = recorded.get(network, {}).get("losses")
        # Equal, value for value, to the cell's: the same network (None: the cell recorded none).
        losses[network] = {
            "losses": found["losses"],
            "same_as_cell": found["losses"] == cell_losses if cell_losses else None,
        }
    if "training" not in study or runner.commands:  # a cached retrain keeps the record of its run
        trained_here = any(f"--output_dir={output / 'train'}" in c.split() for c in runner.commands)
        reused = reused_artifacts(
            runner.work, runner.results, args.task, args.row, args.seed, runner.commands
        )
        if not trained_here:  # a retrain cached by an earlier study whose result file is gone
            record = command_record(training_log(output / "train"))
            reused.append(
                {
                    "artifact": str(output / "train"),
                    "commands": [record.read_text().strip()],
                    "recorded_in": [str(record)],
                }
            )
        study = {
            "task": args.task,
            "row": args.row,
            "train_seed": args.seed,
            "training_steps": steps,
            "every_steps": every,
            "validation_seeds": seeds,
            "training": {
                "losses": losses,
                "log_every_steps": log_every(steps),
                "train_wall_s": round(time.time() - started, 1) if trained_here else None,
                "commands": runner.commands,
                "reused_artifacts": reused,
                "command": args.command_line,
                "git_commit": runner.commit,
                "machine": machine(),
            },
            "checkpoints": {},
        }
        write_json_atomically(target, study)
    for step in range(every, steps + 1, every):
        key = str(step)
        if key in study["checkpoints"]:
            print(f"step {key}: done ({study['checkpoints'][key]['success_rate']:.1f}%)", flush=True)
            continue
        checkpoint = get_step_checkpoint_dir(output / "train", steps, step) / "pretrained_model"
        runner.commands = []
        evaluated = time.time()
        info = runner.evaluate(
            checkpoint, args.task, seeds[0], args.episodes, [], output / f"eval_step{step}"
        )
        study["checkpoints"][key] = {
            "step": step,
            **validation_record(info, runner, evaluated, args.command_line, runner.commit),
        }
        write_json_atomically(target, study)
        print(
            f"step {key}: {study['checkpoints'][key]['success_rate']:.1f}% over "
            f"{study['checkpoints'][key]['episodes']} validation episodes",
            flush=True,
        )
    return 0


def open_loop_fit(args: argparse.Namespace) -> int:
    """Diagnostic: how well each trained row reproduces its *training* actions, open loop.

    For frames of the task's 10 visual demos, sample a chunk (the cells' evaluation sampler) and
    compare it with the demonstrated actions in the normalized action space, against the
    predict-the-mean baseline. A weak signal where the expert's actions are saturated bang-bang
    controls (MetaWorld's): a chunk that switches a step early scores badly yet succeeds.
    """
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets import LeRobotDataset, resolve_delta_timestamps
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import lerobot_policy_codig  # noqa: F401  (registers the policy types)

    work, scale = args.work.resolve(), SCALES[args.scale]
    visual = work / "data" / args.task / "visual10"
    candidates = {"mm": prior_dir(work, args.task, args.seed, ROWS["mm"].motion_demos, ROWS["mm"].size)}
    candidates |= {
        row: cell_run_dir(work, args.task, args.seed, row) / "train" for row in ROWS if row != "mm"
    }
    rows = {}
    for row, run_dir in candidates.items():
        checkpoint = last_checkpoint(run_dir)
        if not (checkpoint / "model.safetensors").exists():
            continue
        overrides = [flag.replace("--policy.", "--", 1) for flag in scale.eval_sampler]
        config = PreTrainedConfig.from_pretrained(checkpoint, cli_overrides=overrides)
        policy = get_policy_class(config.type).from_pretrained(checkpoint, config=config)
        preprocessor, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
        meta = LeRobotDataset("local/visual10", root=visual).meta
        dataset = LeRobotDataset(
            "local/visual10", root=visual, delta_timestamps=resolve_delta_timestamps(policy.config, meta)
        )
        frames = list(range(0, len(dataset), max(len(dataset) // 32, 1)))[:32]
        batch = preprocessor(torch.utils.data.default_collate([dataset[i] for i in frames]))
        policy.reset()
        torch.manual_seed(0)
        predicted = policy.predict_action_chunk(batch)
        start = policy.config.n_obs_steps - 1
        target = batch["action"][:, start : start + predicted.shape[1]]
        rows[row] = {
            "normalized_mse": float(((predicted - target) ** 2).mean()),
            "mean_baseline_mse": float(((target - target.mean(dim=(0, 1))) ** 2).mean()),
            "frames": len(frames),
            "checkpoint": str(checkpoint),
        }
        print(
            f"{row:<12} open-loop MSE {rows[row]['normalized_mse']:.3f} (predict-the-mean {rows[row]['mean_baseline_mse']:.3f})"
        )
    result = {
        "task": args.task,
        "train_seed": args.seed,
        "rows": rows,
        "sampler": list(scale.eval_sampler),
        "command": args.command_line,
        "git_commit": git_commit(),
        "machine": machine(),
    }
    target_file = args.results / "open_loop" / f"{args.task}__seed{args.seed}.json"
    target_file.parent.mkdir(parents=True, exist_ok=True)
    target_file.write_text(json.dumps(result, indent=2))
    return 0


def add_validation_study_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a study of one trained cell on validation seeds (guidance-scale, checkpoints)."""
    parser.add_argument("--task", default="box-close-v3", choices=TASKS)
    parser.add_argument("--row", default="codig", choices=sorted(ROWS))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--seed-start", type=int, default=VALIDATION_SEEDS.start)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--work", type=Path, default=Path("outputs/bench"))
    parser.add_argument("--results", type=Path, default=Path("results/metaworld"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    sweep = commands.add_parser("run", help="run (or resume) a sweep of cells")
    sweep.add_argument("--tasks", type=lambda s: s.split(","), default=list(TASKS))
    sweep.add_argument(
        "--rows", type=lambda s: s.split(","), default=list(dict.fromkeys(TABLE1_ROWS + TABLE2_ROWS))
    )
    sweep.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[1])
    sweep.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    sweep.add_argument("--device", default="cpu")
    sweep.add_argument("--work", type=Path, default=Path("outputs/bench"))
    sweep.add_argument("--results", type=Path, default=Path("results/metaworld"))
    sweep.add_argument("--stop-on-error", action="store_true")
    report = commands.add_parser("report", help="write RESULTS.md and plots from the cell files")
    report.add_argument("--results", type=Path, default=Path("results/metaworld"))
    report.add_argument("--output", type=Path, default=Path("RESULTS.md"))
    fit = commands.add_parser(
        "fit", help="diagnostic: open-loop fit of trained rows to their training actions"
    )
    fit.add_argument("--task", default="box-close-v3", choices=TASKS)
    fit.add_argument("--seed", type=int, default=1)
    fit.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    fit.add_argument("--work", type=Path, default=Path("outputs/bench"))
    fit.add_argument("--results", type=Path, default=Path("results/metaworld"))
    losses = commands.add_parser(
        "losses", help="add the logged training losses to cell files written before cells recorded them"
    )
    losses.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    losses.add_argument("--work", type=Path, default=Path("outputs/bench"))
    losses.add_argument("--results", type=Path, default=Path("results/metaworld"))
    losses.add_argument("--again", action="store_true", help="also redo the losses this command added before")
    artifacts = commands.add_parser(
        "artifacts",
        help="add, to cell files written before cells recorded them, the commands that made their reused "
        "data and priors",
    )
    artifacts.add_argument("--work", type=Path, default=Path("outputs/bench"))
    artifacts.add_argument("--results", type=Path, default=Path("results/metaworld"))
    artifacts.add_argument("--again", action="store_true", help="also redo what this command added before")
    study = commands.add_parser(
        "guidance-scale", help="success of a trained CoDiG cell against w (Eq. 14), on validation seeds"
    )
    add_validation_study_arguments(study)
    study.add_argument(
        "--scales", type=lambda s: [float(x) for x in s.split(",")], default=[0.0, 0.5, 1.0, 1.5]
    )
    checkpoints = commands.add_parser(
        "checkpoints",
        help="success of a visual row at intermediate checkpoints (retrained with --save_freq), on validation seeds",
    )
    add_validation_study_arguments(checkpoints)
    checkpoints.add_argument(
        "--every",
        type=int,
        default=None,
        help="steps between checkpoints (default: a quarter of the schedule)",
    )
    args = parser.parse_args(argv)
    args.command_line = " ".join(
        ["python -m lerobot_codig.bench", *(argv if argv is not None else sys.argv[1:])]
    )
    for row in getattr(args, "rows", []):
        if row not in ROWS:
            parser.error(f"--rows: unknown row {row!r}; choose from {sorted(ROWS)}")
    for task in getattr(args, "tasks", []):
        if task not in TASKS:
            parser.error(f"--tasks: {task!r} is not one of the benchmark tasks {list(TASKS)}")
    if args.command == "run":
        return run_sweep(args)
    if args.command == "fit":
        return open_loop_fit(args)
    if args.command == "guidance-scale":
        return guidance_scale_study(args)
    if args.command == "checkpoints":
        return checkpoint_study(args)
    if args.command == "losses":
        return add_training_losses(args)
    if args.command == "artifacts":
        return add_reused_artifacts(args)
    from lerobot_codig.bench_report import write_report

    return write_report(args.results, args.output)


if __name__ == "__main__":
    sys.exit(main())
