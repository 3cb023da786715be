"""Resolving CoDiG checkpoints (a local folder or a Hub repo id) through huggingface_hub, with
errors that say what is wrong and how to fix it."""

from __future__ import annotations

import functools
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import draccus
import torch
from huggingface_hub import hf_hub_download, snapshot_download
from huggingface_hub.constants import CONFIG_NAME, SAFETENSORS_SINGLE_FILE
from huggingface_hub.errors import (
    EntryNotFoundError,
    HFValidationError,
    LocalEntryNotFoundError,
    RepositoryNotFoundError,
    RevisionNotFoundError,
)
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.processor import NormalizerProcessorStep, PolicyProcessorPipeline
from lerobot.utils.constants import POLICY_PREPROCESSOR_DEFAULT_NAME
from safetensors import SafetensorError
from safetensors.torch import load_file


@dataclass(frozen=True)
class ResolvedCheckpoint:
    """Where a checkpoint's files are on disk, and where they came from."""

    source: str  # the path or repo id as the user gave it
    revision: str | None  # the revision asked for (Hub only)
    folder: Path  # local folder holding config.json and model.safetensors
    commit: str | None  # the Hub commit the files were resolved to (None for a local folder)


class CheckpointNotCachedError(LocalEntryNotFoundError):
    """A Hub repo id that is neither in the local cache nor reachable (offline). A subclass of
    huggingface_hub's ``LocalEntryNotFoundError`` (itself a ``FileNotFoundError``), so code that catches
    either still does; only the message is more helpful."""


def not_cached_message(field_name: str, source: str, revision: str | None) -> str:
    return (
        f"{field_name}={source!r} (revision {revision or 'main'}) is not in the local Hugging Face cache "
        "and the Hub cannot be reached (offline, HF_HUB_OFFLINE=1, or no network); no local folder of "
        f"that name exists either. Download it first with `hf download {source}` while online, or give "
        "a local checkpoint folder."
    )


def install_offline_hint() -> None:
    """Make ``PreTrainedConfig.from_pretrained`` say how to fix a repo id missing from an offline cache.

    ``lerobot-eval --policy.path=org/name`` (and ``lerobot-train --policy.path=...``) read the policy
    config through LeRobot's ``PreTrainedConfig.from_pretrained`` before any policy code runs; offline,
    huggingface_hub's error there only says "check your connection". This wraps that one method so the
    same ``LocalEntryNotFoundError`` is raised as :class:`CheckpointNotCachedError` (a subclass) with the
    message of :func:`not_cached_message`. Nothing else changes, for any policy type. Idempotent.
    """
    original = PreTrainedConfig.__dict__["from_pretrained"].__func__
    if getattr(original, "_codig_offline_hint", False):
        return

    @functools.wraps(original)
    def from_pretrained(cls, pretrained_name_or_path, *args, **kwargs):
        try:
            return original(cls, pretrained_name_or_path, *args, **kwargs)
        except CheckpointNotCachedError:
            raise
        except LocalEntryNotFoundError as error:
            raise CheckpointNotCachedError(
                not_cached_message("policy.path", str(pretrained_name_or_path), kwargs.get("revision"))
            ) from error

    from_pretrained._codig_offline_hint = True
    PreTrainedConfig.from_pretrained = classmethod(from_pretrained)


def _looks_like_local_path(source: str) -> bool:
    return source.startswith((".", "/", "~")) or source.count("/") != 1 or Path(source).exists()


def resolve_checkpoint(
    source: str | Path, revision: str | None = None, field_name: str = "path"
) -> ResolvedCheckpoint:
    """Find ``config.json`` and ``model.safetensors`` of a policy checkpoint.

    A local folder is used as is; anything else is a Hub repo id resolved by ``hf_hub_download``,
    which honours ``HF_HUB_OFFLINE=1`` and the local cache.
    """
    source = str(source)
    local = Path(source).expanduser()
    if local.is_dir():
        for filename in (CONFIG_NAME, SAFETENSORS_SINGLE_FILE):
            if not (local / filename).is_file():
                raise FileNotFoundError(
                    f"{field_name}={source!r}: the folder has no {filename}. Point it at a checkpoint's "
                    f"'pretrained_model' folder (e.g. outputs/train/<run>/checkpoints/last/pretrained_model)."
                )
        return ResolvedCheckpoint(source, revision, local, None)
    if _looks_like_local_path(source):
        raise FileNotFoundError(
            f"{field_name}={source!r}: no such folder. Give the 'pretrained_model' folder of a checkpoint "
            "(e.g. outputs/train/<run>/checkpoints/last/pretrained_model) or a Hub repo id 'org/name'."
        )
    try:
        # One snapshot holds the config, the weights and the processors' files.
        folder = Path(
            snapshot_download(repo_id=source, revision=revision, allow_patterns=["*.json", "*.safetensors"])
        )
    except LocalEntryNotFoundError as error:
        raise CheckpointNotCachedError(not_cached_message(field_name, source, revision)) from error
    except (RepositoryNotFoundError, RevisionNotFoundError, EntryNotFoundError, HFValidationError) as error:
        raise FileNotFoundError(
            f"{field_name}={source!r} (revision {revision or 'main'}) could not be resolved on the Hub: "
            f"{type(error).__name__}: {error}. Check the repo id and revision, or give a local folder."
        ) from error
    if not (folder / CONFIG_NAME).is_file() or not (folder / SAFETENSORS_SINGLE_FILE).is_file():
        raise FileNotFoundError(
            f"{field_name}={source!r} (revision {revision or 'main'}): the Hub snapshot {folder} lacks "
            f"{CONFIG_NAME} or {SAFETENSORS_SINGLE_FILE}; it is not a LeRobot policy checkpoint."
        )
    return ResolvedCheckpoint(source, revision, folder, folder.name)


def load_checkpoint_config(checkpoint: ResolvedCheckpoint, field_name: str = "path") -> PreTrainedConfig:
    config_file = checkpoint.folder / CONFIG_NAME
    try:
        return PreTrainedConfig.from_pretrained(checkpoint.folder)
    except Exception as error:  # a config that draccus cannot parse, or an unregistered type
        raise ValueError(
            f"{field_name}={checkpoint.source!r}: cannot read the policy config {config_file}: {error}"
        ) from error


class CorruptCheckpointError(ValueError):
    """A checkpoint's model.safetensors that cannot be read, or whose tensors do not fit its config."""


def unreadable_weights_message(
    field_name: str, source: str, weights_file: str | Path, error: BaseException
) -> str:
    return (
        f"{field_name}={source!r}: the weights file {weights_file} is unreadable "
        f"(truncated or corrupted?): {error}. Re-download or re-export the checkpoint."
    )


def load_checkpoint_weights(
    checkpoint: ResolvedCheckpoint, field_name: str = "path"
) -> dict[str, torch.Tensor]:
    weights_file = checkpoint.folder / SAFETENSORS_SINGLE_FILE
    try:
        return load_file(str(weights_file))
    except (SafetensorError, OSError, ValueError) as error:
        raise CorruptCheckpointError(
            unreadable_weights_message(field_name, checkpoint.source, weights_file, error)
        ) from error


def non_finite_tensors(tensors: dict[str, torch.Tensor]) -> list[str]:
    """Names of the floating-point tensors holding a NaN or an infinity."""
    return [
        name
        for name, tensor in tensors.items()
        if torch.is_floating_point(tensor) and not bool(torch.isfinite(tensor).all())
    ]


def saved_features(source: str | Path, revision: str | None = None) -> dict[str, dict[str, PolicyFeature]]:
    """``input_features`` and ``output_features`` as written in a checkpoint's config.json.

    ``make_policy`` overwrites a loaded config's ``output_features`` with the env's (or dataset's) before
    the policy is built, so the checkpoint's own action feature is only known from the file.
    """
    local = Path(str(source)).expanduser()
    if local.is_dir():
        config_file = local / CONFIG_NAME
    else:
        config_file = Path(hf_hub_download(repo_id=str(source), filename=CONFIG_NAME, revision=revision))
    encoded = json.loads(config_file.read_text())
    return {
        group: {
            key: PolicyFeature(type=FeatureType[value["type"]], shape=tuple(value["shape"]))
            for key, value in (encoded.get(group) or {}).items()
        }
        for group in ("input_features", "output_features")
    }


def load_checkpoint_statistics(
    checkpoint: ResolvedCheckpoint, field_name: str = "path"
) -> dict[str, dict[str, torch.Tensor]]:
    """The normalization statistics saved in a checkpoint's preprocessor, per feature."""
    preprocessor_file = checkpoint.folder / f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json"
    if not preprocessor_file.is_file():
        raise FileNotFoundError(
            f"{field_name}={checkpoint.source!r}: {preprocessor_file} is missing, so the checkpoint's "
            "normalization statistics are unknown. Use a checkpoint folder written by lerobot-train."
        )
    preprocessor = PolicyProcessorPipeline.from_pretrained(
        checkpoint.folder, config_filename=preprocessor_file.name
    )
    normalizers = [step for step in preprocessor.steps if isinstance(step, NormalizerProcessorStep)]
    if not normalizers:
        raise ValueError(f"{field_name}={checkpoint.source!r}: {preprocessor_file} has no normalizer step.")
    statistics: dict[str, dict[str, torch.Tensor]] = {}
    for name, tensor in normalizers[0].state_dict().items():  # {"<feature>.<stat>": tensor}
        feature, stat = name.rsplit(".", 1)
        statistics.setdefault(feature, {})[stat] = tensor
    return statistics


def strip_prefix(state_dict: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {key.removeprefix(prefix): value for key, value in state_dict.items() if key.startswith(prefix)}


def encode_config(config: PreTrainedConfig) -> dict[str, Any]:
    """A policy config as the JSON dict LeRobot writes to config.json (with its ``type``)."""
    return json.loads(json.dumps(draccus.encode(config, PreTrainedConfig)))


def decode_config(encoded: dict[str, Any]) -> PreTrainedConfig:
    """Inverse of :func:`encode_config`, through LeRobot's own config loading."""
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / CONFIG_NAME).write_text(json.dumps(encoded))
        return PreTrainedConfig.from_pretrained(folder)
