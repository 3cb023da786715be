"""Inference latency of one action chunk at batch 1: what a robot waits for when its action queue runs
out. Timed: the preprocessor (normalization, once per chunk), ``predict_action_chunk`` (observation
encoding once for each network, then the denoising loop under ``torch.inference_mode``) and the
postprocessor. Samplers: DDPM with as many steps as training (100) and DDIM with 10 steps.

Candidates: composed CoDiG (``codig_guidance``: prior + guidance at every step), the parameter-matched
``codig_dit`` (twice as deep; wider) and, for reference, the same-size ``codig_dit``. They run alternately,
several rounds, in one process; medians and ratios go to ``results/benchmarks/inference_<preset>_<device>.json``.
The script also counts the calls of each observation encoder and of each DiT per chunk, to show that the
encoders run once per chunk and only the action networks once per denoising step.

    python benchmarks/inference.py
    python benchmarks/inference.py --preset small --device cuda
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from benchmarks.common import (  # noqa: E402
    CAMERA,
    Workspace,
    alternate,
    build_policy,
    candidates,
    dataset_of,
    median,
    parameter_counts,
    result_header,
    synchronize,
    write_result,
)
from lerobot_codig.networks.dit import ActionDiT  # noqa: E402
from lerobot_codig.networks.observation_encoder import ObservationEncoder  # noqa: E402
from lerobot_codig.networks.stacked import StackedActionDiT  # noqa: E402
from lerobot_policy_codig.common.modeling_common import make_noise_scheduler  # noqa: E402

SAMPLERS = {"ddpm_100": ("DDPM", None), "ddim_10": ("DDIM", 10)}
NAMES = [
    "codig_guidance",
    "codig_dit_matched_deep",
    "codig_dit_matched_wide",
    "codig_dit",
    "codig_guidance_unstacked",
]
UNSTACKED = "codig_guidance_unstacked"  # the same policy, its networks evaluated one after the other
TARGET = 1.1


class Runner:
    def __init__(self, candidate, workspace: Workspace, device: str, stacked: bool = True):
        root, repo_id = dataset_of(candidate, workspace)
        self.policy, self.preprocessor, self.postprocessor, dataset = build_policy(
            candidate.make_config(workspace), root, repo_id
        )
        self.policy.eval()
        if not stacked:  # sample with ComposedDenoiser.predict_noise: prior, then guidance, every step
            self.policy._sampling_denoiser = lambda: self.policy.model
        self.device = device
        item = dataset[0]
        # One observation as lerobot-eval hands it over: n_obs_steps frames, batch of 1, raw (unnormalized).
        self.observation = {key: item[key].unsqueeze(0) for key in ("observation.state", CAMERA)}
        self.parameters = parameter_counts(self.policy)
        self.calls = {"encoder": 0, "dit": 0, "stacked_dit": 0}
        for module in self.policy.modules():
            if isinstance(module, ObservationEncoder):
                module.register_forward_hook(lambda *_: self._count("encoder"))
            elif isinstance(module, ActionDiT):
                module.register_forward_hook(lambda *_: self._count("dit"))

    def _count(self, what: str) -> None:
        self.calls[what] += 1

    def use_sampler(self, sampler: str) -> None:
        scheduler_type, steps = SAMPLERS[sampler]
        self.policy.config.noise_scheduler_type = scheduler_type
        self.policy.config.num_inference_steps = steps
        self.policy.noise_scheduler = make_noise_scheduler(self.policy.config)

    def chunk(self) -> torch.Tensor:
        self.policy.reset()
        batch = self.preprocessor(dict(self.observation))
        actions = self.policy.predict_action_chunk(batch)
        return self.postprocessor(actions)

    def time_chunk(self) -> float:
        synchronize(self.device)
        start = time.perf_counter()
        self.chunk()
        synchronize(self.device)
        return (time.perf_counter() - start) * 1000

    def count_calls(self) -> dict[str, int]:
        """Calls per chunk of the observation encoders, of ActionDiT modules, and of the stacked DiTs
        (one call evaluates every DiT of the composition for one denoising step)."""
        self.calls.update(encoder=0, dit=0, stacked_dit=0)
        original = StackedActionDiT.__call__

        def counted(stacked, *args, **kwargs):
            self._count("stacked_dit")
            return original(stacked, *args, **kwargs)

        StackedActionDiT.__call__ = counted
        try:
            self.chunk()
        finally:
            StackedActionDiT.__call__ = original
        return dict(self.calls)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="tiny", choices=["tiny", "small", "base"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats-ddpm", type=int, default=15)
    parser.add_argument("--repeats-ddim", type=int, default=40)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--workspace", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    temporary = None
    if args.workspace is None:
        temporary = tempfile.TemporaryDirectory(prefix="codig_bench_")
        args.workspace = temporary.name
    result = result_header("inference", args.device)
    workspace = Workspace(Path(args.workspace))
    found = candidates(args.preset, args.device)
    base = found["codig_guidance"]
    found[UNSTACKED] = type(base)(
        UNSTACKED,
        base.description + ", networks evaluated one by one (no stacking)",
        base.make_config,
        base.dataset,
    )
    runners = {name: Runner(found[name], workspace, args.device, stacked=name != UNSTACKED) for name in NAMES}
    for name, runner in runners.items():
        print(f"  {name}: {runner.parameters['total']:,} parameters")

    per_sampler = {}
    for sampler in SAMPLERS:
        for runner in runners.values():
            runner.use_sampler(sampler)
            runner.chunk()  # warm-up
        calls = {name: runner.count_calls() for name, runner in runners.items()}
        repeats = args.repeats_ddpm if sampler.startswith("ddpm") else args.repeats_ddim
        samples = alternate(NAMES, repeats, lambda name: runners[name].time_chunk())
        medians = {name: median(values) for name, values in samples.items()}
        ratios = {f"codig_guidance / {name}": medians["codig_guidance"] / medians[name] for name in NAMES[1:]}
        targets = {key: value <= TARGET for key, value in ratios.items() if "matched" in key}
        print(f"\n{sampler}: median ms per chunk (batch 1)")
        for name in NAMES:
            print(
                f"  {name:26s} {medians[name]:8.1f} ms   per chunk: encoder calls {calls[name]['encoder']}, "
                f"stacked-DiT calls {calls[name]['stacked_dit']}, ActionDiT module calls {calls[name]['dit']}"
            )
        for key, value in ratios.items():
            verdict = f"  target <= {TARGET}: {'met' if targets[key] else 'MISSED'}" if key in targets else ""
            print(f"  {key} = {value:.3f}{verdict}")
        per_sampler[sampler] = {
            "median_ms": medians,
            "samples_ms": samples,
            "calls_per_chunk": calls,
            "ratios": ratios,
            "target": TARGET,
            "target_met": targets,
        }

    result.update(
        {
            "settings": {
                "preset": args.preset,
                "batch_size": 1,
                "threads": args.threads,
                "repeats": {"ddpm_100": args.repeats_ddpm, "ddim_10": args.repeats_ddim},
                "timed": "preprocessor + predict_action_chunk (inference_mode) + postprocessor",
            },
            "candidates": {
                name: {"description": found[name].description, "parameters": runners[name].parameters}
                for name in NAMES
            },
            "samplers": per_sampler,
        }
    )
    write_result(result, f"inference_{args.preset}_{args.device.split(':')[0]}.json")
    if temporary is not None:
        temporary.cleanup()


if __name__ == "__main__":
    main()
