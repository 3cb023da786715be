"""Scale: ``accelerate launch --num_processes 2 lerobot-train`` on the CPU (gloo), DDP sees only the
trainable parameters, and ``lerobot-train --resume=true`` continues a ``codig_guidance`` run exactly,
without the prior's folder."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_policy_codig import CoDiGMotionConfig
from tests.lerobot_helpers import (
    OFFLINE_ENV,
    VENV_BIN,
    build,
    load_for_policy,
    run_cli,
    save_checkpoint,
    train_steps,
    write_dataset,
)
from tests.test_end_to_end import train_args
from tests.test_policies import SMALL

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("mp_data")
    write_dataset(root / "motion", episodes=3, seed=0)
    write_dataset(root / "visual", episodes=2, camera=True, action_offset=0.3, seed=1)
    return root


@pytest.fixture(scope="module")
def prior(data, tmp_path_factory) -> Path:
    config = CoDiGMotionConfig(**SMALL)
    dataset = load_for_policy(data / "motion", config)
    policy, pre, post = build(config, dataset)
    train_steps(policy, pre, dataset, steps=2)
    return save_checkpoint(policy, pre, post, tmp_path_factory.mktemp("mp_prior") / "pretrained_model")


# --- DDP: only the trainable parameters are synchronised, and every one of them is used -------------

DDP_PROBE = r"""
import json, sys, tempfile, time
sys.path.insert(0, sys.argv[1])
import torch, torch.distributed as dist
from lerobot_policy_codig import CoDiGConfig, CoDiGMotionConfig
from tests.lerobot_helpers import build, load_for_policy
from tests.test_policies import SMALL

policy_type, dataset_root, prior = sys.argv[2], sys.argv[3], sys.argv[4]
dist.init_process_group("gloo", init_method=f"file://{tempfile.mkdtemp()}/store", rank=0, world_size=1)
config = CoDiGMotionConfig(**SMALL) if policy_type == "codig_motion" else CoDiGConfig(**SMALL, motion_prior_path=prior)
dataset = load_for_policy(dataset_root, config)
policy, preprocessor, _ = build(config, dataset)
policy.train()
# find_unused_parameters=False: the second forward fails if any trainable parameter got no gradient.
ddp = torch.nn.parallel.DistributedDataParallel(policy, find_unused_parameters=False)
optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
loader = iter(torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=True))
for _ in range(3):
    loss, _ = ddp(preprocessor(next(loader)))
    loss.backward()
    optimizer.step()
    optimizer.zero_grad()
info = ddp._get_ddp_logging_data()
trainable = [p for p in policy.parameters() if p.requires_grad]
frozen = [p for p in policy.parameters() if not p.requires_grad]
print(json.dumps({
    "synchronised_tensors": info["num_parameter_tensors"], "synchronised_bytes": info["total_parameter_size_bytes"],
    "trainable_tensors": len(trainable), "trainable_bytes": sum(p.numel() * p.element_size() for p in trainable),
    "frozen_tensors": len(frozen),
    "guidance_tensors": len(list(policy.model.guidance.parameters())) if policy_type == "codig_guidance" else None,
}))
del ddp
time.sleep(0.2)
dist.destroy_process_group()
"""


@pytest.mark.parametrize("policy_type", ["codig_motion", "codig_guidance"])
def test_ddp_synchronises_only_the_trainable_parameters_and_uses_all_of_them(data, prior, policy_type):
    dataset = data / ("motion" if policy_type == "codig_motion" else "visual")
    result = subprocess.run(
        [sys.executable, "-c", DDP_PROBE, str(ROOT), policy_type, str(dataset), str(prior)],
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, **OFFLINE_ENV},
    )
    assert result.returncode == 0, result.stderr[-4000:]
    info = json.loads(result.stdout.strip().splitlines()[-1])
    assert info["synchronised_tensors"] == info["trainable_tensors"]
    assert info["synchronised_bytes"] == info["trainable_bytes"]
    if policy_type == "codig_guidance":
        assert info["frozen_tensors"] > 0  # the prior: present in the module, absent from the reducer
        assert info["synchronised_tensors"] == info["guidance_tensors"]


# --- accelerate launch --num_processes 2 lerobot-train (CPU, gloo) ----------------------------------

# A known PyTorch deadlock can stop a gloo process at exit, after training and checkpointing are done:
# the DDP reducer frees ProcessGroupGloo while holding the GIL, and gloo's worker thread waits for the
# GIL to free a finished work item (pytorch/pytorch#56297). It is outside LeRobot and this plugin.
EXIT_GRACE_S = 30


def accelerate_train(args: list[str], cwd: Path, log: Path, timeout: int = 300) -> tuple[int | None, str]:
    """``accelerate launch --multi_gpu --num_processes 2 lerobot-train ...`` on the CPU.

    ``--multi_gpu`` selects accelerate's torchrun launcher (two processes); lerobot-train's
    ``--policy.device=cpu`` makes each process's Accelerator use the CPU, so torch.distributed runs
    over gloo. (``accelerate launch --cpu`` would start a single process.) Returns (exit code, or
    None if the run finished but the launcher had to be stopped at exit; the log).
    """
    env = {**os.environ, **OFFLINE_ENV, "HF_HOME": str(cwd / "hf_home"), "OMP_NUM_THREADS": "1"}
    command = [
        str(VENV_BIN / "accelerate"),
        "launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "--num_cpu_threads_per_process",
        "1",
        str(VENV_BIN / "lerobot-train"),
        *args[1:],
    ]
    with log.open("w") as out:
        process = subprocess.Popen(
            command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        started, finished_at = time.monotonic(), None
        while process.poll() is None:
            time.sleep(1)
            text = log.read_text()
            if finished_at is None and "End of training" in text:
                finished_at = time.monotonic()
            overdue = finished_at is not None and time.monotonic() - finished_at > EXIT_GRACE_S
            if overdue or time.monotonic() - started > timeout:
                os.killpg(process.pid, signal.SIGKILL)  # the launcher's own session: it and its two workers
                process.wait()
                if overdue:
                    warnings.warn(
                        "the gloo processes did not exit after 'End of training' (pytorch/pytorch#56297); "
                        "stopped them",
                        stacklevel=2,
                    )
                    return None, log.read_text()
                raise AssertionError(f"accelerate launch timed out:\n{log.read_text()[-6000:]}")
    return process.returncode, log.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("policy_type", ["codig_motion", "codig_guidance"])
def test_accelerate_launch_two_processes_on_the_cpu(data, prior, tmp_path, policy_type):
    dataset = data / ("motion" if policy_type == "codig_motion" else "visual")
    args = [*train_args(dataset, tmp_path / "run", steps=4), f"--policy.type={policy_type}", "--seed=1"]
    if policy_type == "codig_guidance":
        args.append(f"--policy.motion_prior_path={prior}")
    returncode, log = accelerate_train(args, tmp_path, tmp_path / "train.log")
    assert returncode in (0, None), log[-6000:]
    assert "Effective batch size: 4 x 2 = 8" in log
    assert "Expected to have finished reduction" not in log  # DDP's unused-parameter error
    # lerobot-train builds DDP with find_unused_parameters=True; DDP then reports whether it found any.
    assert "did not find any unused parameters in the forward pass" in log
    assert "step:4 " in log and "End of training" in log
    folder = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    weights = load_file(folder / "model.safetensors")
    assert int(weights["training_step"]) == 4
    if policy_type == "codig_guidance":
        for key, value in load_file(prior / "model.safetensors").items():
            if key.startswith("model."):  # the frozen prior went through DDP training untouched
                assert torch.equal(weights["model.prior." + key.removeprefix("model.")], value), key
        assert weights["model.guidance.dit.final_layer.linear.weight"].abs().sum() > 0  # guidance trained


# --- lerobot-train --resume=true ----------------------------------------------------------------------


def logged_losses(text: str) -> dict[int, str]:
    losses = {}
    for line in text.splitlines():
        if " step:" in line and " loss:" in line:
            fields = dict(field.split(":", 1) for field in line.split() if ":" in field)
            losses[int(fields["step"])] = fields["loss"]
    return losses


@pytest.mark.slow
def test_resume_continues_a_codig_run_exactly_without_the_prior_folder(data, prior, tmp_path):
    prior_copy = tmp_path / "prior_copy"
    shutil.copytree(prior, prior_copy)
    full = tmp_path / "full"
    args = [
        *train_args(data / "visual", full, steps=6),
        "--save_freq=3",
        "--policy.type=codig_guidance",
        f"--policy.motion_prior_path={prior_copy}",
        "--seed=1",
    ]
    uninterrupted = run_cli(args, cwd=tmp_path)

    # The same run, interrupted after its step-3 checkpoint: a copy that stops there.
    resumed = tmp_path / "resumed"
    shutil.copytree(full, resumed, symlinks=True)
    shutil.rmtree(resumed / "checkpoints" / "000006")
    (resumed / "checkpoints" / "last").unlink()
    (resumed / "checkpoints" / "last").symlink_to("000003")
    shutil.rmtree(prior_copy)  # the checkpoint carries the prior
    continued = run_cli(
        [
            "lerobot-train",
            f"--config_path={resumed / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}",
            "--resume=true",
            f"--output_dir={resumed}",
        ],
        cwd=tmp_path,
    )

    full_losses = logged_losses(uninterrupted.stdout + uninterrupted.stderr)
    resumed_losses = logged_losses(continued.stdout + continued.stderr)
    assert sorted(full_losses) == [1, 2, 3, 4, 5, 6] and sorted(resumed_losses) == [4, 5, 6]
    assert all(resumed_losses[step] == full_losses[step] for step in (4, 5, 6)), (full_losses, resumed_losses)

    # Not only the logged (rounded) losses: the final weights and optimizer state are identical.
    end_full, end_resumed = full / "checkpoints" / "000006", resumed / "checkpoints" / "000006"
    for name in ("pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors"):
        a, b = load_file(end_full / name), load_file(end_resumed / name)
        assert a.keys() == b.keys()
        assert all(torch.equal(a[key], b[key]) for key in a), name
    for name in (
        "training_state/scheduler_state.json",
        "training_state/training_step.json",
        "training_state/optimizer_param_groups.json",
    ):
        assert json.loads((end_full / name).read_text()) == json.loads((end_resumed / name).read_text()), name
