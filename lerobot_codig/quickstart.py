"""The whole CoDiG workflow on one MetaWorld task, through LeRobot's own entry points.

1. ``codig-collect-metaworld``: visual demos (camera + state + action) and motion-only demos
   (state + action, never rendered) from MetaWorld's scripted expert, on demonstration seeds;
2. ``lerobot-train --policy.type=codig_motion`` on the motion demos (Eq. 15);
3. ``lerobot-train --policy.type=codig_guidance --policy.motion_prior_path=<2>`` on the visual demos (Eq. 16);
4. ``lerobot-train --policy.type=codig_dit`` on the same visual demos (the baseline, Eq. 7);
5. ``lerobot-eval --env.type=metaworld_fast`` for all three on held-out seeds (>= 1000);
6. one table, also written to ``<output>/summary.json``.

Stages whose output already exists are skipped, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_codig.data.collect_metaworld import (
    EVAL_SEED_START,
    MOTION_DEMO_SEED_START,
    VISUAL_DEMO_SEED_START,
)
from lerobot_codig.stages import bin_path, last_checkpoint, lerobot_train_command, stage_environment


@dataclass(frozen=True)
class QuickstartPlan:
    task: str = "box-close-v3"
    visual_demos: int = 10
    motion_demos: int = 50
    image_size: int = 96
    preset: str = "tiny"
    motion_steps: int = 1500
    guidance_steps: int = 1000
    dit_steps: int = 1000
    batch_size: int = 32
    eval_episodes: int = 10
    eval_batch_size: int = 10
    episode_length: int = 200
    # Evaluation samples with DDIM in 10 steps (the training schedule is unchanged).
    eval_inference_steps: int = 10
    seed: int = 1000


QUICK = {
    "visual_demos": 3,
    "motion_demos": 10,
    "motion_steps": 200,
    "guidance_steps": 150,
    "dit_steps": 150,
    "batch_size": 16,
    "eval_episodes": 2,
    "eval_batch_size": 2,
    "episode_length": 120,
}


def run(command: list[str], log: Path) -> None:
    """Run one stage, its full output in ``log``; fail with the log's tail if it fails."""
    log.parent.mkdir(parents=True, exist_ok=True)
    print(f"  $ {' '.join(command)}", flush=True)
    with open(log, "w") as handle:
        process = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, env=stage_environment())
    if process.returncode != 0:
        tail = log.read_text()[-3000:]
        raise SystemExit(f"stage failed ({process.returncode}); last lines of {log}:\n{tail}")


def train_command(
    plan: QuickstartPlan, policy_type: str, dataset: Path, output: Path, steps: int, extra: list[str]
) -> list[str]:
    return lerobot_train_command(
        policy_type,
        dataset,
        output,
        steps=steps,
        batch_size=plan.batch_size,
        log_freq=max(steps // 10, 1),
        seed=plan.seed,
        device="cpu",
        extra=[
            f"--policy.dit_preset={plan.preset}",
            f"--policy.image_size=[{plan.image_size},{plan.image_size}]",
            f"--policy.scheduler_warmup_steps={min(500, steps // 10)}",
            *extra,
        ],
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--output", type=Path, default=Path("outputs/quickstart"))
    parser.add_argument(
        "--quick", action="store_true", help="fewer demos, steps and episodes: a first look in minutes"
    )
    parser.add_argument("--task", default=QuickstartPlan.task)
    parser.add_argument("--fresh", action="store_true", help="delete --output first instead of resuming")
    args = parser.parse_args(argv)
    plan = QuickstartPlan(task=args.task, **(QUICK if args.quick else {}))
    output: Path = args.output.resolve()
    if args.fresh and output.exists():
        shutil.rmtree(output)
    output.mkdir(parents=True, exist_ok=True)
    (output / "plan.json").write_text(json.dumps(asdict(plan), indent=2))
    started = time.time()
    logs = output / "logs"

    visual, motion = output / "data" / "visual", output / "data" / "motion"
    print(
        f"[1/5] collecting {plan.visual_demos} visual and {plan.motion_demos} motion-only demos of {plan.task}"
    )
    for mode, root, count, seed in (
        ("visual", visual, plan.visual_demos, VISUAL_DEMO_SEED_START),
        ("motion", motion, plan.motion_demos, MOTION_DEMO_SEED_START),
    ):
        if not (root / "meta" / "info.json").exists():
            run(
                [
                    bin_path("codig-collect-metaworld"),
                    f"--task={plan.task}",
                    f"--mode={mode}",
                    f"--episodes={count}",
                    f"--seed-start={seed}",
                    f"--image-size={plan.image_size}",
                    f"--root={root}",
                    f"--repo-id=local/{root.name}",
                    "--only-successful",
                    "--overwrite",
                ],
                logs / f"collect_{mode}.log",
            )

    runs = {
        "codig_motion": (motion, plan.motion_steps, []),
        "codig_guidance": (
            visual,
            plan.guidance_steps,
            [f"--policy.motion_prior_path={last_checkpoint(output / 'train' / 'codig_motion')}"],
        ),
        "codig_dit": (visual, plan.dit_steps, []),
    }
    for index, (policy_type, (dataset, steps, extra)) in enumerate(runs.items(), start=2):
        run_dir = output / "train" / policy_type
        print(f"[{min(index, 4)}/5] lerobot-train {policy_type} on {dataset.name} ({steps} steps)")
        if not (last_checkpoint(run_dir) / "model.safetensors").exists():
            shutil.rmtree(
                run_dir, ignore_errors=True
            )  # a half-finished run: lerobot-train refuses existing dirs
            run(
                train_command(plan, policy_type, dataset, run_dir, steps, extra),
                logs / f"train_{policy_type}.log",
            )

    print(f"[5/5] lerobot-eval on {plan.eval_episodes} held-out episodes (seeds {plan.seed}..)")
    assert plan.seed >= EVAL_SEED_START
    rows = []
    for policy_type in runs:
        eval_dir = output / "eval" / policy_type
        info_file = eval_dir / "eval_info.json"
        if not info_file.exists():
            shutil.rmtree(eval_dir, ignore_errors=True)
            run(
                [
                    bin_path("lerobot-eval"),
                    f"--policy.path={last_checkpoint(output / 'train' / policy_type)}",
                    "--env.type=metaworld_fast",
                    f"--env.task={plan.task}",
                    f"--env.image_size={plan.image_size}",
                    f"--env.episode_length={plan.episode_length}",
                    f"--eval.n_episodes={plan.eval_episodes}",
                    f"--eval.batch_size={plan.eval_batch_size}",
                    f"--seed={plan.seed}",
                    "--policy.device=cpu",
                    "--policy.noise_scheduler_type=DDIM",
                    f"--policy.num_inference_steps={plan.eval_inference_steps}",
                    f"--output_dir={eval_dir}",
                ],
                logs / f"eval_{policy_type}.log",
            )
        overall = json.loads(info_file.read_text())["overall"]
        data_used = {
            "codig_motion": f"{plan.motion_demos} motion",
            "codig_guidance": f"{plan.visual_demos} visual + {plan.motion_demos} motion",
            "codig_dit": f"{plan.visual_demos} visual",
        }[policy_type]
        rows.append(
            {
                "policy": policy_type,
                "data": data_used,
                "success_rate": overall["pc_success"],
                "episodes": overall["n_episodes"],
                "videos": str(eval_dir / "videos"),
            }
        )

    from lerobot_codig.bench import git_commit, machine

    summary = {
        "plan": asdict(plan),
        "rows": rows,
        "wall_time_s": round(time.time() - started, 1),
        "command": " ".join(
            ["python -m lerobot_codig.quickstart", *(argv if argv is not None else sys.argv[1:])]
        ),
        "git_commit": git_commit(),
        "machine": machine(),
        "note": "wall time includes the stages run by this invocation only (finished stages are skipped)",
    }
    (output / "summary.json").write_text(json.dumps(summary, indent=2))
    print()
    print(f"{'policy':<16}{'data used':<26}{'success %':>10}{'episodes':>10}")
    for row in rows:
        print(f"{row['policy']:<16}{row['data']:<26}{row['success_rate']:>10.1f}{row['episodes']:>10}")
    print(f"\ncheckpoints: {output / 'train'}/<policy>/checkpoints/last/pretrained_model")
    print(f"eval videos: {output / 'eval'}/<policy>/videos")
    print(f"summary:     {output / 'summary.json'}  (wall time {summary['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
