"""Data throughput: training samples per second of ``codig_motion`` reading a motion-only dataset versus
reading the same episodes from the visual dataset, video included.

``codig_motion`` uses ``observation.state`` only, but LeRobot 0.6.1's dataset decodes every video key
of every sample it is asked for; the motion-only copy (``codig-motion-dataset from-lerobot``, here
:func:`lerobot_codig.data.motion_only.from_lerobot`) has no video at all. Both loops are lerobot-train's:
an ``EpisodeAwareSampler`` (shuffled, ``drop_n_last_frames``), a DataLoader, the preprocessor, then
forward, backward, clipping and the optimizer step. Reported per source: samples per second for the
whole step, and for the data part alone (loading, decoding, collating, normalizing).

    python benchmarks/data_throughput.py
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
    Workspace,
    alternate,
    build_policy,
    median,
    result_header,
    synchronize,
    write_result,
)

GRAD_CLIP_NORM = 10.0
SOURCES = {
    "motion_only": ("motion", "local/bench_motion"),
    "visual_with_video": ("visual", "local/bench_visual"),
}


def cycle(loader):
    while True:
        yield from loader


class Runner:
    def __init__(self, workspace: Workspace, source: str, batch_size: int, num_workers: int, device: str):
        from lerobot.datasets import EpisodeAwareSampler

        from lerobot_policy_codig import CoDiGMotionConfig

        folder, repo_id = SOURCES[source]
        config = CoDiGMotionConfig(device=device, push_to_hub=False)
        torch.manual_seed(0)
        self.policy, self.preprocessor, _, dataset = build_policy(config, getattr(workspace, folder), repo_id)
        self.policy.train()
        self.optimizer = config.get_optimizer_preset().build(self.policy.get_optim_params())
        self.camera_keys = dataset.meta.camera_keys
        self.decoded_keys = sorted(key for key in dataset[0] if key in dataset.meta.camera_keys)
        sampler = EpisodeAwareSampler(
            dataset.meta.episodes["dataset_from_index"],
            dataset.meta.episodes["dataset_to_index"],
            episode_indices_to_use=dataset.episodes,
            drop_n_last_frames=config.drop_n_last_frames,
            shuffle=True,
            seed=0,
            absolute_to_relative_idx=dataset.absolute_to_relative_idx,
        )
        loader = torch.utils.data.DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            num_workers=num_workers,
            drop_last=True,
            persistent_workers=num_workers > 0,
        )
        self.batches = cycle(loader)
        self.batch_size = batch_size
        self.device = device

    def next_batch(self):
        batch = next(self.batches)
        for key in self.camera_keys:  # as lerobot-train
            if key in batch and batch[key].dtype == torch.uint8:
                batch[key] = batch[key].to(dtype=torch.float32) / 255.0
        return self.preprocessor(batch)

    def train(self, steps: int) -> float:
        """Samples per second of ``steps`` full training steps."""
        synchronize(self.device)
        start = time.perf_counter()
        for _ in range(steps):
            loss, _ = self.policy.forward(self.next_batch())
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), GRAD_CLIP_NORM)
            self.optimizer.step()
            self.optimizer.zero_grad()
            loss.item()
        synchronize(self.device)
        return steps * self.batch_size / (time.perf_counter() - start)

    def data_only(self, steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            self.next_batch()
        return steps * self.batch_size / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3, help="batches per measurement")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--num-workers", type=int, default=0, help="DataLoader workers (0: on the critical path)"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--workspace", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    temporary = None
    if args.workspace is None:
        temporary = tempfile.TemporaryDirectory(prefix="codig_bench_")
        args.workspace = temporary.name
    result = result_header("data_throughput", args.device)
    workspace = Workspace(Path(args.workspace), episodes=args.episodes)
    runners = {
        source: Runner(workspace, source, args.batch_size, args.num_workers, args.device)
        for source in SOURCES
    }
    for source, runner in runners.items():
        runner.train(1)  # warm-up (and the decoder's first open)
        print(f"  {source}: camera keys decoded per sample: {runner.decoded_keys or 'none'}")

    measured = {}
    for mode, measure in (("train", Runner.train), ("data_only", Runner.data_only)):
        samples = alternate(
            list(SOURCES), args.repeats, lambda source, run=measure: run(runners[source], args.steps)
        )
        medians = {source: median(values) for source, values in samples.items()}
        ratio = medians["motion_only"] / medians["visual_with_video"]
        measured[mode] = {
            "median_samples_per_s": medians,
            "samples": samples,
            "speedup_motion_only_vs_visual": ratio,
        }
        print(f"\n{mode}: median samples/s (batch {args.batch_size}, {args.num_workers} workers)")
        for source, value in medians.items():
            print(f"  {source:20s} {value:9.1f}")
        print(f"  motion-only / visual = {ratio:.2f}x")

    result.update(
        {
            "settings": {
                "policy": "codig_motion (tiny)",
                "batch_size": args.batch_size,
                "steps": args.steps,
                "repeats": args.repeats,
                "num_workers": args.num_workers,
                "threads": args.threads,
                "episodes": args.episodes,
                "frames_per_episode": workspace.frames,
                "camera": "96x96 video",
                "n_obs_steps": 2,
            },
            "decoded_camera_keys": {source: runner.decoded_keys for source, runner in runners.items()},
            "results": measured,
        }
    )
    write_result(result, f"data_throughput_{args.device.split(':')[0]}.json")
    if temporary is not None:
        temporary.cleanup()


if __name__ == "__main__":
    main()
