"""Training step time (forward, backward, gradient clipping, optimizer step) at batch 64, and peak memory.

Candidates, built with LeRobot's factories on a 96x96-camera dataset written on the spot:

- ``conv`` group (the CPU default vision): ``codig_motion`` (state only), ``codig_guidance`` (its frozen
  prior's forward pass included), ``codig_dit`` of the guidance network's size, and two ``codig_dit`` with
  as many parameters as prior + guidance (twice as deep; wider);
- ``resnet18`` group: the same with ResNet-18 vision, plus LeRobot's ``diffusion`` policy (ResNet-18, its
  smallest backbone, and a UNet shrunk to a comparable parameter count).

Candidates run alternately, several rounds, in one process; medians and ratios are printed and written to
``results/benchmarks/train_step_<preset>_<device>.json``. Peak memory is measured per candidate in a fresh
subprocess (the peak resident set over the training steps, minus the resident set before them; on CUDA,
``torch.cuda.max_memory_allocated``).

    python benchmarks/train_step.py                      # tiny preset, CPU
    python benchmarks/train_step.py --preset small --device cuda --repeats 20
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from benchmarks.common import (  # noqa: E402
    Workspace,
    alternate,
    batches,
    build_policy,
    candidates,
    current_rss,
    dataset_of,
    diffusion_candidate,
    median,
    parameter_counts,
    peak_rss,
    peak_rss_reset,
    result_header,
    synchronize,
    write_result,
)

GRAD_CLIP_NORM = 10.0  # lerobot-train's default (the policies' optimizer presets)
DIFFUSION_DOWN_DIMS = (
    48,
    96,
    192,
)  # with ResNet-18: ~14.2M parameters, vs ~13.8M for codig_guidance_resnet18


def group_candidates(preset: str, device: str, group: str):
    found = candidates(preset, device, vision_backbone=group)
    if group == "resnet18":
        found["diffusion"] = diffusion_candidate(device, DIFFUSION_DOWN_DIMS)
    return found


class Runner:
    """One candidate, ready to train: policy, optimizer, preprocessed batches."""

    def __init__(self, candidate, workspace: Workspace, batch_size: int, device: str, num_batches: int = 2):
        root, repo_id = dataset_of(candidate, workspace)
        config = candidate.make_config(workspace)
        self.policy, preprocessor, _, dataset = build_policy(config, root, repo_id)
        self.policy.train()
        self.optimizer = config.get_optimizer_preset().build(self.policy.get_optim_params())
        self.batches = batches(dataset, preprocessor, batch_size, num_batches)
        self.device = device
        self.calls = 0
        self.parameters = parameter_counts(self.policy)

    def step(self) -> None:
        batch = self.batches[self.calls % len(self.batches)]
        self.calls += 1
        loss, _ = self.policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), GRAD_CLIP_NORM)
        self.optimizer.step()
        self.optimizer.zero_grad()
        loss.item()

    def time_steps(self, steps: int) -> float:
        synchronize(self.device)
        start = time.perf_counter()
        for _ in range(steps):
            self.step()
        synchronize(self.device)
        return (time.perf_counter() - start) / steps * 1000


def memory_child(args) -> None:
    """In a fresh process: peak memory of ``--steps-memory`` training steps of one candidate."""
    torch.set_num_threads(args.threads)
    workspace = Workspace(Path(args.workspace))
    group = (
        "resnet18" if args.memory_child.endswith("resnet18") or args.memory_child == "diffusion" else "conv"
    )
    candidate = group_candidates(args.preset, args.device, group)[args.memory_child]
    runner = Runner(candidate, workspace, args.batch_size, args.device)
    if args.device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
        before = torch.cuda.memory_allocated()
    before_rss = peak_rss_reset()
    for _ in range(args.steps_memory):
        runner.step()
    result = {
        "peak_rss_bytes": peak_rss(),
        "training_rss_increase_bytes": peak_rss() - before_rss,
        "rss_before_training_bytes": before_rss,
        "rss_after_bytes": current_rss(),
    }
    if args.device.startswith("cuda"):
        result["cuda_peak_allocated_bytes"] = torch.cuda.max_memory_allocated()
        result["cuda_training_increase_bytes"] = torch.cuda.max_memory_allocated() - before
    print("MEMORY " + json.dumps(result))


def measure_memory(args, names: list[str]) -> dict[str, dict]:
    memory = {}
    for name in names:
        command = [
            sys.executable,
            __file__,
            "--memory-child",
            name,
            "--workspace",
            args.workspace,
            "--preset",
            args.preset,
            "--device",
            args.device,
            "--batch-size",
            str(args.batch_size),
            "--threads",
            str(args.threads),
            "--steps-memory",
            str(args.steps_memory),
            "--groups",
            *args.groups,
        ]
        out = subprocess.run(command, capture_output=True, text=True, timeout=900)
        line = next((line for line in out.stdout.splitlines() if line.startswith("MEMORY ")), None)
        if line is None:
            raise RuntimeError(f"memory run of {name} failed:\n{out.stderr[-3000:]}")
        memory[name] = json.loads(line.removeprefix("MEMORY "))
        print(
            f"  memory {name}: training +{memory[name]['training_rss_increase_bytes'] / 2**20:.0f} MiB, "
            f"process peak {memory[name]['peak_rss_bytes'] / 2**20:.0f} MiB",
            flush=True,
        )
    return memory


RATIOS = [
    # (numerator, denominator, target or None, what)
    (
        "codig_guidance",
        "codig_dit_matched_deep",
        1.0,
        "no slower than the parameter-matched codig_dit (deep)",
    ),
    (
        "codig_guidance",
        "codig_dit_matched_wide",
        1.0,
        "no slower than the parameter-matched codig_dit (wide)",
    ),
    ("codig_guidance", "codig_dit", 1.35, "at most 1.35x the same-size codig_dit"),
    ("codig_motion", "codig_dit", None, "motion model vs vision DiT"),
    (
        "codig_guidance_resnet18",
        "codig_dit_matched_deep_resnet18",
        1.0,
        "no slower than parameter-matched (deep)",
    ),
    (
        "codig_guidance_resnet18",
        "codig_dit_matched_wide_resnet18",
        1.0,
        "no slower than parameter-matched (wide)",
    ),
    ("codig_guidance_resnet18", "codig_dit_resnet18", 1.35, "at most 1.35x the same-size codig_dit"),
    ("codig_guidance_resnet18", "diffusion", None, "vs LeRobot diffusion of comparable size"),
]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="tiny", choices=["tiny", "small", "base"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=7, help="rounds over the candidates of the conv group")
    parser.add_argument("--steps", type=int, default=2, help="training steps per candidate per round (conv)")
    parser.add_argument("--repeats-resnet18", type=int, default=5)
    parser.add_argument("--steps-resnet18", type=int, default=1)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--groups", nargs="+", default=["conv", "resnet18"], choices=["conv", "resnet18"])
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (the CPU is shared; 1 is steadier)"
    )
    parser.add_argument("--steps-memory", type=int, default=2)
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument(
        "--workspace", default=None, help="where the datasets are written (default: a temp dir)"
    )
    parser.add_argument("--memory-child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        return memory_child(args)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    temporary = None
    if args.workspace is None:
        temporary = tempfile.TemporaryDirectory(prefix="codig_bench_")
        args.workspace = temporary.name
    result = result_header("train_step", args.device)
    workspace = Workspace(Path(args.workspace))
    found, runners, samples, rounds = {}, {}, {}, {}
    for group in args.groups:  # each group alternates its own candidates
        group_found = group_candidates(args.preset, args.device, group)
        found.update(group_found)
        repeats, steps = (
            (args.repeats, args.steps) if group == "conv" else (args.repeats_resnet18, args.steps_resnet18)
        )
        print(
            f"{group}: {len(group_found)} candidates ({args.preset}, batch {args.batch_size}, "
            f"{args.threads} thread(s), {repeats} rounds of {steps} step(s))",
            flush=True,
        )
        group_runners = {
            name: Runner(c, workspace, args.batch_size, args.device) for name, c in group_found.items()
        }
        for name, runner in group_runners.items():
            print(
                f"  {name}: {runner.parameters['total']:,} parameters ({runner.parameters['trainable']:,} trainable)"
            )
            for _ in range(args.warmup):
                runner.step()
        samples.update(
            alternate(
                list(group_runners), repeats, lambda name, rs=group_runners, n=steps: rs[name].time_steps(n)
            )
        )
        rounds[group] = {"repeats": repeats, "steps_per_round": steps, "candidates": list(group_runners)}
        runners.update(group_runners)
    medians = {name: median(values) for name, values in samples.items()}
    print("\nmedian ms per training step:")
    for name, value in medians.items():
        print(f"  {name:34s} {value:9.1f} ms   ({', '.join(f'{v:.0f}' for v in samples[name])})")
    ratios = []
    print("\nratios:")
    for numerator, denominator, target, what in RATIOS:
        if numerator in medians and denominator in medians:
            ratio = medians[numerator] / medians[denominator]
            met = None if target is None else ratio <= target
            ratios.append(
                {
                    "numerator": numerator,
                    "denominator": denominator,
                    "ratio": ratio,
                    "target": target,
                    "met": met,
                    "what": what,
                }
            )
            verdict = "" if target is None else f"  target <= {target}: {'met' if met else 'MISSED'}"
            print(f"  {numerator} / {denominator} = {ratio:.3f}{verdict}")

    memory = {} if args.no_memory else measure_memory(args, list(runners))
    result.update(
        {
            "settings": {
                "preset": args.preset,
                "batch_size": args.batch_size,
                "groups": rounds,
                "warmup_steps": args.warmup,
                "threads": args.threads,
                "grad_clip_norm": GRAD_CLIP_NORM,
                "image_size": 96,
                "horizon": 16,
                "n_obs_steps": 2,
            },
            "candidates": {
                name: {
                    "description": found[name].description,
                    "parameters": runners[name].parameters,
                    "median_ms": medians[name],
                    "samples_ms": samples[name],
                    "memory": memory.get(name),
                }
                for name in runners
            },
            "ratios": ratios,
        }
    )
    write_result(result, f"train_step_{args.preset}_{args.device.split(':')[0]}.json")
    if temporary is not None:
        temporary.cleanup()


if __name__ == "__main__":
    main()
