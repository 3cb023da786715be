"""What the benchmark scripts share: a small LeRobotDataset written on the spot (96x96 video camera,
4-d state and action, MetaWorld-like), policies built through LeRobot's own factories exactly as
``lerobot-train`` builds them, the candidate list, timing helpers and the JSON result files.

Nothing is downloaded: vision backbones start from scratch (``pretrained_backbone_weights=None``).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")

import datasets  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs import FeatureType, PolicyFeature  # noqa: E402

datasets.disable_progress_bars()
ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "benchmarks"
STATE_DIM = ACTION_DIM = 4
IMAGE_SIZE = 96
CAMERA = "observation.image"


# --- machine, results ------------------------------------------------------------------------------


def git(*args: str) -> str | None:
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(device: str) -> dict[str, Any]:
    import lerobot

    info = {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "lerobot": getattr(lerobot, "__version__", "?"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "device": device,
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name()
    return info


def result_header(name: str, device: str) -> dict[str, Any]:
    status = git("status", "--porcelain", "--untracked-files=no")
    return {
        "benchmark": name,
        "command": " ".join(["python", *[str(arg) for arg in sys.argv]]),
        "commit": git("rev-parse", "HEAD"),
        "working_tree_modified": bool(status) if status is not None else None,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": machine_info(device),
    }


def write_result(result: dict[str, Any], filename: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / filename
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")
    return path


def median(values: list[float]) -> float:
    return statistics.median(values)


def alternate(candidates: list[str], repeats: int, measure: Callable[[str], float]) -> dict[str, list[float]]:
    """Run ``measure`` on each candidate in turn, ``repeats`` rounds, rotating the order every round so
    that no candidate always follows the same one (load drift and caches hit all alike)."""
    samples: dict[str, list[float]] = {name: [] for name in candidates}
    for round_index in range(repeats):
        shift = round_index % len(candidates)
        for name in candidates[shift:] + candidates[:shift]:
            samples[name].append(measure(name))
    return samples


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def peak_rss_reset() -> int:
    """Reset the kernel's peak-RSS mark of this process (Linux ``clear_refs`` 5); returns the RSS now."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")
    return current_rss()


def _status_kib(field_name: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field_name + ":"):
            return int(line.split()[1])
    return 0


def current_rss() -> int:
    return _status_kib("VmRSS") * 1024


def peak_rss() -> int:
    return _status_kib("VmHWM") * 1024


# --- data -------------------------------------------------------------------------------------------


def _frame_image(state: np.ndarray, step: int, rng: np.random.Generator) -> np.ndarray:
    """A camera-like picture: a smooth background and a bright square that moves with the state."""
    grid = np.linspace(0, 1, IMAGE_SIZE, dtype=np.float32)
    image = np.empty((IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.float32)
    image[..., 0] = grid[None, :] * 0.6
    image[..., 1] = grid[:, None] * 0.4
    image[..., 2] = 0.3 + 0.1 * np.sin(step / 5)
    row = int((state[0] + 1) / 2 * (IMAGE_SIZE - 16))
    col = int((state[1] + 1) / 2 * (IMAGE_SIZE - 16))
    image[row : row + 16, col : col + 16] = (0.9, 0.8, 0.2)
    image += rng.normal(0, 0.02, image.shape).astype(np.float32)
    return (np.clip(image, 0, 1) * 255).astype(np.uint8)


def write_visual_dataset(
    root: Path, episodes: int, frames: int, repo_id: str = "local/bench_visual", seed: int = 0
):
    """A LeRobotDataset v3 with ``observation.state`` (4), ``action`` (4) and one 96x96 video camera."""
    from lerobot.datasets import LeRobotDataset

    if (root / "meta" / "info.json").is_file():
        return LeRobotDataset(repo_id, root=root)
    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (STATE_DIM,),
            "names": [f"s{i}" for i in range(STATE_DIM)],
        },
        "action": {"dtype": "float32", "shape": (ACTION_DIM,), "names": [f"a{i}" for i in range(ACTION_DIM)]},
        CAMERA: {
            "dtype": "video",
            "shape": (IMAGE_SIZE, IMAGE_SIZE, 3),
            "names": ["height", "width", "channels"],
        },
    }
    dataset = LeRobotDataset.create(repo_id=repo_id, fps=10, features=features, root=root, use_videos=True)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        phase = rng.uniform(0, 2 * np.pi, size=STATE_DIM)
        for step in range(frames):
            state = np.sin(phase + 0.1 * step).astype(np.float32)
            dataset.add_frame(
                {
                    "observation.state": state,
                    "action": (0.5 * np.cos(phase + 0.1 * step)).astype(np.float32),
                    CAMERA: _frame_image(state, step, rng),
                    "task": "close the box",
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return dataset


def write_motion_copy(visual_root: Path, motion_root: Path, repo_id: str = "local/bench_motion") -> Path:
    """The same episodes through the motion-only adapter (``codig-motion-dataset from-lerobot``)."""
    from lerobot_codig.data.motion_only import from_lerobot

    if not (motion_root / "meta" / "info.json").is_file():
        from_lerobot(motion_root, root=visual_root, output_repo_id=repo_id)
    return motion_root


@dataclass
class Workspace:
    """Datasets (and the prior checkpoint) shared by every candidate of one invocation."""

    root: Path
    episodes: int = 8
    frames: int = 40
    visual: Path = field(init=False)
    motion: Path = field(init=False)
    priors: dict[str, Path] = field(default_factory=dict)

    def __post_init__(self):
        self.visual = self.root / "visual"
        self.motion = self.root / "motion"
        write_visual_dataset(self.visual, self.episodes, self.frames)
        write_motion_copy(self.visual, self.motion)

    def prior(self, preset: str, device: str) -> Path:
        """An (untrained) ``codig_motion`` checkpoint of the preset, written as lerobot-train writes it."""
        if preset not in self.priors:
            from lerobot_policy_codig import CoDiGMotionConfig

            config = CoDiGMotionConfig(device=device, push_to_hub=False, dit_preset=preset)
            policy, pre, post, _ = build_policy(config, self.motion, "local/bench_motion")
            folder = self.root / f"prior_{preset}" / "pretrained_model"
            policy.save_pretrained(folder)
            pre.save_pretrained(folder)
            post.save_pretrained(folder)
            self.priors[preset] = folder
        return self.priors[preset]


def load_dataset(root: Path, repo_id: str, config):
    from lerobot.datasets import LeRobotDataset, resolve_delta_timestamps

    meta = LeRobotDataset(repo_id, root=root)
    return LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(config, meta.meta))


def build_policy(config, root: Path, repo_id: str):
    """Policy and processors exactly as lerobot-train builds them; returns them and the dataset."""
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    dataset = load_dataset(root, repo_id, config)
    policy = make_policy(config, ds_meta=dataset.meta)
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    return policy, preprocessor, postprocessor, dataset


# --- candidates -------------------------------------------------------------------------------------


def count_parameters(module: torch.nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def _denoiser_parameters(preset: str, camera: bool, **overrides) -> int:
    from lerobot_policy_codig import CoDiGDiTConfig, CoDiGMotionConfig
    from lerobot_policy_codig.common.modeling_common import build_denoiser

    config = (CoDiGDiTConfig if camera else CoDiGMotionConfig)(device="cpu", dit_preset=preset, **overrides)
    config.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,))}
    if camera:
        config.input_features[CAMERA] = PolicyFeature(FeatureType.VISUAL, (3, IMAGE_SIZE, IMAGE_SIZE))
    config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))}
    return count_parameters(build_denoiser(config))


@functools.lru_cache
def matched_dit_sizes(preset: str) -> dict[str, dict[str, int]]:
    """``codig_dit`` sizes with as many parameters as prior + guidance: one deeper (same width), one wider
    (same depth, width a multiple of the head count). The camera encoder is in both sides of the
    balance (guidance and codig_dit have the same one), so the search runs with the small conv encoder
    and holds for any vision backbone."""
    from lerobot_codig.networks.dit import DIT_PRESETS

    size = DIT_PRESETS[preset]
    target = _denoiser_parameters(preset, camera=False) + _denoiser_parameters(preset, camera=True)
    deep = min(
        range(size.depth, 4 * size.depth + 1),
        key=lambda depth: abs(_denoiser_parameters(preset, True, dit_depth=depth) - target),
    )
    widths = range(size.hidden_dim, 2 * size.hidden_dim + 1, size.num_heads)
    wide = min(
        widths, key=lambda width: abs(_denoiser_parameters(preset, True, dit_hidden_dim=width) - target)
    )
    return {
        "deep": {"dit_depth": deep},
        "wide": {"dit_hidden_dim": wide},
        "target_parameters": {"prior_plus_guidance": target},
    }


@dataclass
class Candidate:
    name: str
    description: str
    make_config: Callable[[Workspace], Any]
    dataset: str  # "visual" or "motion"


def candidates(preset: str, device: str, vision_backbone: str = "conv") -> dict[str, Candidate]:
    """Policies compared, for one DiT preset and one vision backbone ("conv" or "resnet18")."""
    from lerobot_policy_codig import CoDiGConfig, CoDiGDiTConfig, CoDiGMotionConfig

    common = {"device": device, "push_to_hub": False, "dit_preset": preset}
    vision = {} if vision_backbone == "conv" else {"vision_backbone": vision_backbone}
    sizes = matched_dit_sizes(preset)
    suffix = "" if vision_backbone == "conv" else f"_{vision_backbone}"
    found = {
        f"codig_guidance{suffix}": Candidate(
            f"codig_guidance{suffix}",
            f"CoDiG: frozen {preset} codig_motion prior + {preset} guidance ({vision_backbone} vision)",
            lambda ws: CoDiGConfig(**common, **vision, motion_prior_path=str(ws.prior(preset, device))),
            "visual",
        ),
        f"codig_dit{suffix}": Candidate(
            f"codig_dit{suffix}",
            f"codig_dit of the guidance network's size ({preset}, {vision_backbone} vision)",
            lambda ws: CoDiGDiTConfig(**common, **vision),
            "visual",
        ),
        f"codig_dit_matched_deep{suffix}": Candidate(
            f"codig_dit_matched_deep{suffix}",
            f"codig_dit with prior+guidance's parameters: depth {sizes['deep']['dit_depth']}",
            lambda ws: CoDiGDiTConfig(**common, **vision, **sizes["deep"]),
            "visual",
        ),
        f"codig_dit_matched_wide{suffix}": Candidate(
            f"codig_dit_matched_wide{suffix}",
            f"codig_dit with prior+guidance's parameters: width {sizes['wide']['dit_hidden_dim']}",
            lambda ws: CoDiGDiTConfig(**common, **vision, **sizes["wide"]),
            "visual",
        ),
    }
    if vision_backbone == "conv":
        found["codig_motion"] = Candidate(
            "codig_motion",
            f"codig_motion ({preset}), state only, on the motion-only dataset",
            lambda ws: CoDiGMotionConfig(**common),
            "motion",
        )
    return found


def diffusion_candidate(device: str, down_dims: tuple[int, ...]) -> Candidate:
    """LeRobot's diffusion policy with our chunking (horizon 16, 2 observations, 8 actions) and no download."""
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    return Candidate(
        "diffusion",
        f"LeRobot diffusion (ResNet-18 from scratch, UNet down_dims={list(down_dims)})",
        lambda ws: DiffusionConfig(
            device=device,
            push_to_hub=False,
            pretrained_backbone_weights=None,
            horizon=16,
            n_action_steps=8,
            n_obs_steps=2,
            down_dims=down_dims,
        ),
        "visual",
    )


def dataset_of(candidate: Candidate, workspace: Workspace) -> tuple[Path, str]:
    if candidate.dataset == "motion":
        return workspace.motion, "local/bench_motion"
    return workspace.visual, "local/bench_visual"


def parameter_counts(policy: torch.nn.Module) -> dict[str, int]:
    return {"total": count_parameters(policy), "trainable": count_parameters(policy, trainable_only=True)}


def batches(dataset, preprocessor, batch_size: int, count: int, seed: int = 0) -> list[dict[str, Any]]:
    """``count`` preprocessed training batches, as lerobot-train feeds them to the policy."""
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=True,
        generator=torch.Generator().manual_seed(seed),
        drop_last=True,
    )
    out = []
    for batch in loader:
        out.append(preprocessor(batch))
        if len(out) == count:
            break
    return out
