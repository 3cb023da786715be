"""Motion-only LeRobotDatasets: proprioception + action, no cameras.

CoDiG trains its motion prior on motion-only data: ``observation.state`` and ``action`` (plus LeRobot's
bookkeeping columns ``timestamp``, ``frame_index``, ``episode_index``, ``index``, ``task_index``) and no
camera feature, so ``lerobot-train`` reads the dataset without decoding any video. This module writes such
datasets (LeRobot v3 format, what ``LeRobotDataset.create`` writes) from three kinds of sources:

``from_lerobot`` / ``codig-motion-dataset from-lerobot``
    Any LeRobotDataset, local (``--root``) or from the Hub (``--repo-id``, resolved through LeRobot's
    ``HF_LEROBOT_HOME`` and the ``huggingface_hub`` cache, so offline it uses what is already cached). Keeps
    state, action and the bookkeeping, drops every camera and every other feature, copies the statistics
    that remain valid. Only ``meta/`` and the ``data/`` parquet files are read: videos are never opened or
    decoded (they need not even be on disk). Feature removal and episode subsetting reuse
    :func:`lerobot.datasets.dataset_tools.modify_features` and
    :func:`lerobot.datasets.dataset_tools.delete_episodes`.

``from_files`` / ``codig-motion-dataset from-files``
    A folder of per-episode ``.npz`` files (or ``.npy`` files holding a dict, or ``.csv`` files) with a state
    array and an action array each, validated before anything is written.

``from_minari`` / ``codig-motion-dataset from-minari``
    A Minari dataset read from its local folder (no download). An observation *spec* picks what becomes
    ``observation.state`` (for FrankaKitchen the robot joints: ``observation[:9]``) and, optionally, what
    becomes the guidance feature ``observation.environment_state`` (object state and goals). Values are
    written unchanged (bit-exact with ``--dtype float64``; with the default ``float32`` they equal the Minari
    arrays cast to float32).

Observation spec syntax (``--state``, ``--env-state``): comma-separated items ``path[index]`` where ``path``
names a key of the (possibly nested) observation dict with ``/`` between levels (``desired_goal/kettle``),
and the optional ``index`` is a slice ``[a:b]``/``[a:b:c]``, an integer ``[i]`` or a list ``[i,j,k]`` on the
last axis. A path naming a dict takes all its leaves, in sorted key order. For a plain ``Box`` observation
use ``observation[...]``. Items are concatenated in the order given.

Safe writing: every writer works in a temporary sibling folder ``.<name>.codig-partial-<pid>-<id>`` and
renames it to the output folder only after ``finalize()`` succeeded, so an interrupted conversion never
leaves a folder that looks like a finished dataset. An existing output is refused unless ``overwrite=True``
(``--overwrite``), in which case the old folder is replaced only once the new one is complete. Leftover
temporary folders of dead processes are removed at the start of the next run for the same output.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import shutil
import sys
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

OBS_STATE = "observation.state"
OBS_ENV_STATE = "observation.environment_state"
ACTION = "action"
BOOKKEEPING_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
CAMERA_DTYPES = ("image", "video")
EPISODE_FILE_SUFFIXES = (".npz", ".npy", ".csv")

_PARTIAL_MARK = ".codig-partial-"
_OLD_MARK = ".codig-old-"


class MotionDatasetError(ValueError):
    """Invalid input for a motion-only conversion. The message names the file, field, value and the fix."""


# ---------------------------------------------------------------------------------------------------------
# Safe writing
# ---------------------------------------------------------------------------------------------------------


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def _temp_siblings(output: Path) -> list[Path]:
    if not output.parent.is_dir():
        return []
    prefixes = (f".{output.name}{_PARTIAL_MARK}", f".{output.name}{_OLD_MARK}")
    return sorted(p for p in output.parent.iterdir() if p.name.startswith(prefixes))


def cleanup_stale_partials(output: str | Path) -> list[Path]:
    """Remove temporary folders left next to ``output`` by conversions whose process is gone.

    Returns the removed folders. Folders of a process that is still running (a concurrent conversion) are
    left alone.
    """
    output = Path(output).absolute()
    removed = []
    for path in _temp_siblings(output):
        match = re.search(r"-(\d+)-[0-9a-f]+(?:-stage)?$", path.name)
        if match and _pid_alive(int(match.group(1))):
            continue  # a conversion still running (failed ones in a live process clean up after themselves)
        if _OLD_MARK in path.name and not output.exists() and _looks_like_dataset(path):
            # Crashed between moving the old dataset aside and moving the new one in: put the old one back.
            os.replace(path, output)
            logger.warning("Restored %s from %s (an --overwrite run was interrupted)", output, path)
            continue
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
        logger.info("Removed leftover temporary folder %s", path)
    return removed


def _looks_like_dataset(path: Path) -> bool:
    return (path / "meta" / "info.json").is_file()


@contextlib.contextmanager
def atomic_output(output: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary sibling path to write a dataset into; move it to ``output`` on success.

    The yielded path does not exist yet (``LeRobotDataset.create`` makes it). If the body raises (or is
    interrupted), the temporary folder is deleted and ``output`` is untouched. With ``overwrite=True`` an
    existing ``output`` is replaced only after the new dataset is complete.
    """
    output = Path(output).absolute()
    cleanup_stale_partials(output)
    if output.exists():
        if not overwrite:
            raise FileExistsError(
                f"Output folder {output} already exists. Pass --overwrite (overwrite=True) to replace it, "
                "or choose another output folder."
            )
        if not output.is_dir() or (any(output.iterdir()) and not _looks_like_dataset(output)):
            raise FileExistsError(
                f"Output {output} exists and is not a LeRobot dataset (no meta/info.json); refusing to "
                "delete it even with --overwrite. Remove it yourself or choose another output folder."
            )
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.parent / f".{output.name}{_PARTIAL_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        yield tmp
        if not _looks_like_dataset(tmp):
            raise RuntimeError(f"internal error: conversion finished but wrote no dataset into {tmp}")
        if output.exists():
            old = output.parent / f".{output.name}{_OLD_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.replace(output, old)
            os.replace(tmp, output)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, output)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(tmp.with_name(tmp.name + "-stage"), ignore_errors=True)
        raise


def _default_repo_id(output: Path) -> str:
    return f"local/{Path(output).name}"


# ---------------------------------------------------------------------------------------------------------
# Validation helpers (shared by from-files and from-minari)
# ---------------------------------------------------------------------------------------------------------


def _as_2d(arr: Any, where: str, field_name: str) -> np.ndarray:
    try:
        arr = np.asarray(arr)
    except Exception as exc:  # ragged lists etc.
        raise MotionDatasetError(
            f"{where}: field '{field_name}' cannot be read as an array ({exc}). Fix: store it as a numeric "
            "array of shape (T, D), one row per frame."
        ) from exc
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise MotionDatasetError(
            f"{where}: field '{field_name}' has dtype {arr.dtype}, not a number type. Fix: store it as a "
            "numeric (float) array of shape (T, D), one row per frame."
        )
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise MotionDatasetError(
            f"{where}: field '{field_name}' has shape {arr.shape}; expected (T, D), one row per frame. "
            "Fix: reshape it to (T, D) (flatten each frame's values)."
        )
    return arr


def _check_finite(arr: np.ndarray, where: str, field_name: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        t, d = (int(i) for i in np.argwhere(bad)[0])
        raise MotionDatasetError(
            f"{where}: field '{field_name}' has a non-finite value {arr[t, d]!r} at frame {t}, dim {d} "
            f"({int(bad.sum())} non-finite values in total). Fix: remove or interpolate those frames, "
            "or drop this episode."
        )


def _check_episode(
    state: np.ndarray,
    action: np.ndarray,
    where: str,
    state_field: str,
    action_field: str,
    min_length: int,
) -> None:
    if len(state) != len(action):
        raise MotionDatasetError(
            f"{where}: field '{state_field}' has {len(state)} frames but field '{action_field}' has "
            f"{len(action)}; state and action need one row per frame (action[t] is the command taken at "
            "state[t]). Fix: trim the longer array (e.g. drop the final state if T+1 observations were "
            "stored)."
        )
    if len(state) < min_length:
        raise MotionDatasetError(
            f"{where}: episode has {len(state)} frames, fewer than the minimum of {min_length} "
            "(--min-length). Fix: drop this episode or lower --min-length."
        )
    _check_finite(state, where, state_field)
    _check_finite(action, where, action_field)


def _check_names(names: Sequence[str] | None, dim: int, flag: str) -> list[str] | None:
    if names is None:
        return None
    names = list(names)
    if len(names) != dim:
        raise MotionDatasetError(
            f"{flag} has {len(names)} names ({names}) but the data has dimension {dim}. Fix: give exactly "
            f"{dim} comma-separated names, or omit {flag}."
        )
    return names


def _check_dtype(dtype: str) -> str:
    if dtype not in ("float32", "float64"):
        raise MotionDatasetError(f"dtype must be 'float32' or 'float64', got {dtype!r}.")
    return dtype


# ---------------------------------------------------------------------------------------------------------
# Writing episodes into a new LeRobotDataset
# ---------------------------------------------------------------------------------------------------------


@dataclass
class _Episode:
    arrays: dict[str, np.ndarray]  # feature name -> (T, D)
    task: str
    where: str = ""


def _write_episodes(
    root: Path,
    repo_id: str,
    fps: int,
    features: dict[str, dict],
    episodes: Iterator[_Episode],
    robot_type: str | None = None,
) -> int:
    """Write episodes with ``LeRobotDataset.create``/``add_frame``/``save_episode``/``finalize``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id=repo_id, fps=fps, features=features, root=root, robot_type=robot_type, use_videos=False
    )
    n = 0
    try:
        for ep in episodes:
            length = len(next(iter(ep.arrays.values())))
            for t in range(length):
                frame = {key: np.ascontiguousarray(arr[t]) for key, arr in ep.arrays.items()}
                frame["task"] = ep.task
                ds.add_frame(frame)
            ds.save_episode()
            n += 1
        if n == 0:
            raise MotionDatasetError("no episode to write.")
        ds.finalize()
    except BaseException:
        with contextlib.suppress(Exception):
            ds.finalize()
        raise
    return n


def _feature(dtype: str, dim: int, names: list[str] | None) -> dict:
    return {"dtype": dtype, "shape": (dim,), "names": names}


# ---------------------------------------------------------------------------------------------------------
# from-files
# ---------------------------------------------------------------------------------------------------------


def _natural_key(path: Path) -> list:
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", path.name)]


def list_episode_files(input_dir: str | Path) -> list[Path]:
    """Episode files (``.npz``, ``.npy``, ``.csv``) in ``input_dir``, in natural name order."""
    input_dir = Path(input_dir)
    if not input_dir.is_dir():
        raise MotionDatasetError(f"input folder {input_dir} does not exist or is not a folder.")
    files = [p for p in input_dir.iterdir() if p.is_file() and p.suffix.lower() in EPISODE_FILE_SUFFIXES]
    if not files:
        raise MotionDatasetError(
            f"no episode files ({', '.join('*' + s for s in EPISODE_FILE_SUFFIXES)}) in {input_dir}. "
            "Fix: point --input at the folder holding one file per episode."
        )
    return sorted(files, key=_natural_key)


def _csv_columns(columns: Sequence[str], key: str) -> list[str]:
    if key in columns:
        return [key]
    pattern = re.compile(rf"^{re.escape(key)}(?:[._]|\[)(\d+)\]?$")
    matched = [(int(m.group(1)), c) for c in columns if (m := pattern.match(c))]
    return [c for _, c in sorted(matched)]


def load_episode_file(path: str | Path, state_key: str = "state", action_key: str = "action") -> dict:
    """Read one episode file into ``{"state": (T, Ds), "action": (T, Da), "task": str | None}``.

    ``.npz``: arrays named ``state_key`` and ``action_key`` (an optional string array ``task``).
    ``.npy``: a dict saved with ``np.save(path, {...})`` (loaded with pickle: only use trusted files).
    ``.csv``: a header row; the state columns are ``<state_key>`` or ``<state_key>_0``, ``<state_key>_1``...
    (also ``<key>.0`` or ``<key>[0]``), likewise for the action; an optional ``task`` column.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    task = None
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as data:
                content = {k: data[k] for k in data.files}
        except Exception as exc:
            raise MotionDatasetError(f"{path}: cannot be read as a .npz file ({exc}).") from exc
    elif suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=True)
        except Exception as exc:
            raise MotionDatasetError(f"{path}: cannot be read as a .npy file ({exc}).") from exc
        if not (raw.dtype == object and raw.shape == () and isinstance(raw.item(), dict)):
            raise MotionDatasetError(
                f"{path}: a .npy episode file must hold a dict saved with np.save(path, {{'{state_key}': "
                f"..., '{action_key}': ...}}); got an array of shape {raw.shape} and dtype {raw.dtype}. "
                "Fix: save a dict, or use .npz (np.savez(path, state=..., action=...))."
            )
        content = dict(raw.item())
    elif suffix == ".csv":
        import pandas as pd

        try:
            df = pd.read_csv(path)
        except Exception as exc:
            raise MotionDatasetError(f"{path}: cannot be read as a .csv file ({exc}).") from exc
        content = {}
        for key in (state_key, action_key):
            cols = _csv_columns(list(df.columns), key)
            if cols:
                values = df[cols].apply(pd.to_numeric, errors="coerce")
                bad = values.isna() & df[cols].notna()
                if bad.to_numpy().any():
                    row, col = np.argwhere(bad.to_numpy())[0]
                    raise MotionDatasetError(
                        f"{path}: column '{cols[col]}' (field '{key}') has the non-numeric value "
                        f"{df[cols].iloc[row, col]!r} at row {row}. Fix: write numbers only."
                    )
                content[key] = values.to_numpy(dtype=np.float64)
        if "task" in df.columns and len(df):
            content["task"] = np.asarray(str(df["task"].iloc[0]))
        csv_hint = f" (CSV columns found: {list(df.columns)})"
    else:
        raise MotionDatasetError(f"{path}: unsupported file type {suffix}; use .npz, .npy or .csv.")

    for key, flag in ((state_key, "--state-key"), (action_key, "--action-key")):
        if key not in content:
            found = csv_hint if suffix == ".csv" else f" (fields found: {sorted(content)})"
            raise MotionDatasetError(
                f"{path}: no field '{key}'{found}. Fix: pass {flag} with the name of that array"
                + (f", or name the columns {key}_0, {key}_1, ..." if suffix == ".csv" else ".")
            )
    if "task" in content:
        task = str(np.asarray(content["task"]).reshape(-1)[0]) if np.asarray(content["task"]).size else None
    state = _as_2d(content[state_key], str(path), state_key)
    action = _as_2d(content[action_key], str(path), action_key)
    return {"state": state, "action": action, "task": task}


def from_files(
    input_dir: str | Path,
    output: str | Path,
    *,
    fps: int,
    state_key: str = "state",
    action_key: str = "action",
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    task: str = "",
    min_length: int = 2,
    dtype: str = "float32",
    robot_type: str | None = None,
    output_repo_id: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a motion-only LeRobotDataset from a folder of per-episode ``.npz``/``.npy``/``.csv`` files.

    Every file is read and validated (fields present, numeric, (T, D) shapes, equal state/action lengths,
    same dims across files, no NaN/inf, at least ``min_length`` frames) before anything is written; the
    first problem raises :class:`MotionDatasetError` naming the file, field, value and fix. Returns the
    output folder.
    """
    dtype = _check_dtype(dtype)
    if not isinstance(fps, int) or fps <= 0:
        raise MotionDatasetError(f"--fps must be a positive integer (frames per second), got {fps!r}.")
    files = list_episode_files(input_dir)
    loaded = []
    first = None
    for path in files:
        ep = load_episode_file(path, state_key, action_key)
        _check_episode(ep["state"], ep["action"], str(path), state_key, action_key, min_length)
        if first is None:
            first = (path, ep["state"].shape[1], ep["action"].shape[1])
        for fld, dim, ref in (
            (state_key, ep["state"].shape[1], first[1]),
            (action_key, ep["action"].shape[1], first[2]),
        ):
            if dim != ref:
                raise MotionDatasetError(
                    f"{path}: field '{fld}' has dimension {dim} but {first[0].name} has dimension {ref}; "
                    f"every episode must have the same '{fld}' dimension. Fix: make the files consistent "
                    "or convert them into separate datasets."
                )
        loaded.append((path, ep))
    assert first is not None
    ds_dim, da_dim = first[1], first[2]
    snames = _check_names(state_names, ds_dim, "--state-names") or [f"state_{i}" for i in range(ds_dim)]
    anames = _check_names(action_names, da_dim, "--action-names") or [f"action_{i}" for i in range(da_dim)]
    features = {OBS_STATE: _feature(dtype, ds_dim, snames), ACTION: _feature(dtype, da_dim, anames)}

    def episodes() -> Iterator[_Episode]:
        for path, ep in loaded:
            yield _Episode(
                arrays={OBS_STATE: ep["state"].astype(dtype), ACTION: ep["action"].astype(dtype)},
                task=ep["task"] if ep["task"] is not None else task,
                where=str(path),
            )

    output = Path(output)
    repo_id = output_repo_id or _default_repo_id(output)
    with atomic_output(output, overwrite) as tmp:
        n = _write_episodes(tmp, repo_id, fps, features, episodes(), robot_type)
    logger.info("Wrote %d episodes to %s", n, output)
    return output.absolute()


# ---------------------------------------------------------------------------------------------------------
# Observation specs (from-minari, and the Kitchen env's observation split)
# ---------------------------------------------------------------------------------------------------------

_ARRAY_ALIASES = ("", "obs", "observation", "observations")


@dataclass(frozen=True)
class SpecItem:
    path: tuple[str, ...]
    index: slice | list[int] | int | None = None
    text: str = ""


@dataclass(frozen=True)
class ObsSpec:
    """A parsed observation spec (see the module docstring for the syntax)."""

    items: tuple[SpecItem, ...] = field(default_factory=tuple)
    text: str = ""

    def __bool__(self) -> bool:
        return bool(self.items)


def _split_top_level(text: str) -> list[str]:
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def _parse_index(text: str, item: str) -> slice | list[int] | int:
    def to_int(tok: str) -> int | None:
        tok = tok.strip()
        if tok == "":
            return None
        try:
            return int(tok)
        except ValueError as exc:
            raise MotionDatasetError(
                f"observation spec item {item!r}: {tok!r} is not an integer. Fix: use [a:b], [i] or [i,j,k]."
            ) from exc

    if ":" in text:
        toks = text.split(":")
        if len(toks) > 3:
            raise MotionDatasetError(f"observation spec item {item!r}: bad slice [{text}].")
        return slice(*[to_int(t) for t in toks])
    if "," in text:
        return [to_int(t) for t in text.split(",")]
    value = to_int(text)
    if value is None:
        raise MotionDatasetError(f"observation spec item {item!r}: empty index []. Fix: drop the brackets.")
    return value


def parse_obs_spec(spec: str | ObsSpec | None) -> ObsSpec:
    """Parse ``"observation[:9],desired_goal"``-style specs (see module docstring)."""
    if isinstance(spec, ObsSpec):
        return spec
    if spec is None or not str(spec).strip():
        return ObsSpec((), "")
    items = []
    for part in _split_top_level(str(spec)):
        match = re.fullmatch(r"([^\[\]]*?)\s*(?:\[([^\[\]]*)\])?", part)
        if match is None:
            raise MotionDatasetError(
                f"observation spec item {part!r} is malformed. Fix: write key/subkey[a:b], e.g. observation[:9]."
            )
        path_text, index_text = match.group(1).strip(), match.group(2)
        path = tuple(seg.strip() for seg in path_text.split("/")) if path_text else ()
        index = _parse_index(index_text, part) if index_text is not None else None
        items.append(SpecItem(path=path, index=index, text=part))
    return ObsSpec(tuple(items), str(spec))


def _leaves(node: Any, prefix: str) -> list[tuple[str, np.ndarray]]:
    if isinstance(node, dict):
        out = []
        for key in sorted(node):
            out.extend(_leaves(node[key], f"{prefix}/{key}" if prefix else str(key)))
        return out
    return [(prefix, np.asarray(node))]


def _resolve(obs: Any, item: SpecItem) -> list[tuple[str, np.ndarray]]:
    node = obs
    if not isinstance(node, dict):
        if len(item.path) <= 1 and (item.path[0] if item.path else "") in _ARRAY_ALIASES:
            return [(item.path[0] if item.path else "observation", np.asarray(node))]
        raise MotionDatasetError(
            f"observation spec item {item.text!r}: the observation is a plain array, not a dict. Fix: use "
            "observation[...] to select from it."
        )
    for depth, seg in enumerate(item.path):
        if not isinstance(node, dict) or seg not in node:
            here = "/".join(item.path[:depth]) or "<top>"
            keys = sorted(node) if isinstance(node, dict) else []
            raise MotionDatasetError(
                f"observation spec item {item.text!r}: no key {seg!r} under {here} (keys there: {keys}). "
                "Fix: use one of those keys, '/' between levels."
            )
        node = node[seg]
    return _leaves(node, "/".join(item.path))


def _vectorize(arr: np.ndarray, batched: bool, label: str) -> np.ndarray:
    want = 2 if batched else 1
    if arr.ndim == want - 1:
        arr = arr[..., None]
    if arr.ndim != want:
        raise MotionDatasetError(
            f"observation key {label!r} has shape {arr.shape}; only vectors can go into a state feature "
            "(images and other multi-dimensional arrays cannot)."
        )
    return arr


def apply_obs_spec(obs: Any, spec: str | ObsSpec, batched: bool = False) -> np.ndarray:
    """Select and concatenate the spec'd parts of one observation (``batched=False``: leaves are ``(d,)``)
    or of a whole episode (``batched=True``: leaves are ``(T, d)``). Returns ``(D,)`` or ``(T, D)``."""
    spec = parse_obs_spec(spec)
    if not spec:
        raise MotionDatasetError("empty observation spec.")
    parts = []
    for item in spec.items:
        for label, arr in _resolve(obs, item):
            arr = _vectorize(arr, batched, label)
            if item.index is not None:
                try:
                    arr = arr[..., item.index]
                except IndexError as exc:
                    raise MotionDatasetError(
                        f"observation spec item {item.text!r}: index out of range for {label!r} of "
                        f"dimension {arr.shape[-1]}."
                    ) from exc
                arr = _vectorize(arr, batched, label)
            parts.append(arr)
    return np.concatenate(parts, axis=-1)


def obs_spec_names(obs: Any, spec: str | ObsSpec) -> list[str]:
    """Per-dimension names for :func:`apply_obs_spec` on a single (unbatched) observation, e.g.
    ``observation[3]`` or ``desired_goal/kettle[0]``."""
    spec = parse_obs_spec(spec)
    names = []
    for item in spec.items:
        for label, arr in _resolve(obs, item):
            dims = np.arange(_vectorize(arr, False, label).shape[-1])
            if item.index is not None:
                dims = np.atleast_1d(dims[item.index])
            names.extend(f"{label}[{int(d)}]" for d in dims)
    return names


# ---------------------------------------------------------------------------------------------------------
# from-minari
# ---------------------------------------------------------------------------------------------------------

MINARI_PRESETS: dict[str, dict[str, Any]] = {}


def _minari_presets() -> dict[str, dict[str, Any]]:
    if not MINARI_PRESETS:
        from lerobot_codig.envs.kitchen import KITCHEN_ENV_STATE_SPEC, KITCHEN_FPS, KITCHEN_STATE_SPEC

        MINARI_PRESETS["franka_kitchen"] = {
            "state_spec": KITCHEN_STATE_SPEC,
            "env_state_spec": KITCHEN_ENV_STATE_SPEC,
            "fps": KITCHEN_FPS,
            "robot_type": "franka",
        }
    return MINARI_PRESETS


@contextlib.contextmanager
def _minari_root(path: str | Path | None) -> Iterator[None]:
    if path is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(path).absolute())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _hdf5_hint(exc: BaseException) -> MotionDatasetError | None:
    if "h5py" in str(exc):
        return MotionDatasetError(
            f"this Minari dataset is stored as HDF5, which needs h5py ({exc}). Fix: "
            "pip install 'minari[hdf5]' (the D4RL kitchen datasets are HDF5)."
        )
    return None


def load_minari_dataset(
    dataset_id: str | None = None, path: str | Path | None = None, minari_root: str | Path | None = None
):
    """Open a local Minari dataset without downloading: ``path`` (the dataset folder or its ``data/``
    folder) or ``dataset_id`` under ``minari_root`` / ``$MINARI_DATASETS_PATH`` / ``~/.minari/datasets``."""
    import minari

    try:
        if path is not None:
            path = Path(path)
            data = path / "data" if (path / "data").is_dir() else path
            if not (data / "metadata.json").is_file():
                raise MotionDatasetError(
                    f"{path} is not a Minari dataset folder (no data/metadata.json). Fix: pass the folder "
                    "that contains data/, e.g. ~/.minari/datasets/D4RL/kitchen/complete-v2."
                )
            return minari.MinariDataset(data)
        if dataset_id is None:
            raise MotionDatasetError("give a Minari dataset --path or --dataset-id.")
        with _minari_root(minari_root):
            try:
                return minari.load_dataset(dataset_id, download=False)
            except FileNotFoundError as exc:
                from minari.storage.datasets_root_dir import get_dataset_path

                raise MotionDatasetError(
                    f"Minari dataset {dataset_id!r} is not in the local folder {get_dataset_path(dataset_id)} "
                    "(nothing is downloaded here). Fix: pass --minari-root (or set MINARI_DATASETS_PATH) to "
                    "the folder holding it, or --path to the dataset folder."
                ) from exc
    except ImportError as exc:
        hint = _hdf5_hint(exc)
        if hint is not None:
            raise hint from exc
        raise


def _parse_episode_list(text: str | Sequence[int] | None) -> list[int] | None:
    if text is None:
        return None
    if not isinstance(text, str):
        return [int(i) for i in text]
    out: list[int] = []
    for tok in text.split(","):
        tok = tok.strip()
        if not tok:
            continue
        if re.fullmatch(r"\d+-\d+", tok):
            a, b = (int(x) for x in tok.split("-"))
            out.extend(range(a, b + 1))
        elif tok.isdigit():
            out.append(int(tok))
        else:
            raise MotionDatasetError(f"--episodes: {tok!r} is not an episode index or a range like 3-7.")
    return out


def _minari_fps(dataset) -> int | None:
    try:
        env = dataset.recover_environment()
    except Exception:  # noqa: BLE001 - env not installed, spec missing...: fall back to --fps
        return None
    try:
        fps = env.metadata.get("render_fps")
        return int(fps) if fps else None
    finally:
        with contextlib.suppress(Exception):
            env.close()


def from_minari(
    output: str | Path,
    *,
    dataset_id: str | None = None,
    path: str | Path | None = None,
    minari_root: str | Path | None = None,
    preset: str | None = None,
    state_spec: str | None = None,
    env_state_spec: str | None = None,
    fps: int | None = None,
    task: str | None = None,
    episodes: Sequence[int] | str | None = None,
    min_length: int = 2,
    dtype: str = "float32",
    robot_type: str | None = None,
    output_repo_id: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a LeRobotDataset from a local Minari dataset.

    ``state_spec`` selects ``observation.state`` (e.g. ``"observation[:9]"``); ``env_state_spec`` (optional)
    selects ``observation.environment_state``. ``preset="franka_kitchen"`` fills both (and fps) to match
    ``--env.type=franka_kitchen``; explicit arguments override the preset, and ``env_state_spec=""`` drops
    the environment state (a pure motion-only dataset). Minari stores T+1 observations for T actions: the
    final observation is dropped. Returns the output folder.
    """
    dtype = _check_dtype(dtype)
    settings: dict[str, Any] = {}
    if preset is not None:
        presets = _minari_presets()
        if preset not in presets:
            raise MotionDatasetError(f"unknown --preset {preset!r}; known presets: {sorted(presets)}.")
        settings.update(presets[preset])
    if state_spec is not None:
        settings["state_spec"] = state_spec
    if env_state_spec is not None:
        settings["env_state_spec"] = env_state_spec
    if fps is not None:
        settings["fps"] = fps
    if robot_type is not None:
        settings["robot_type"] = robot_type
    if not settings.get("state_spec"):
        raise MotionDatasetError(
            "no state spec: pass --state (e.g. 'observation[:9]' for the Kitchen robot joints) or --preset."
        )
    sspec = parse_obs_spec(settings["state_spec"])
    espec = parse_obs_spec(settings.get("env_state_spec"))

    dataset = load_minari_dataset(dataset_id, path, minari_root)
    name = dataset.spec.dataset_id if hasattr(dataset, "spec") else str(dataset_id or path)
    ep_indices = _parse_episode_list(episodes)
    all_ids = list(dataset.episode_indices)
    if ep_indices is None:
        ep_indices = all_ids
    missing = sorted(set(ep_indices) - set(all_ids))
    if missing:
        raise MotionDatasetError(
            f"Minari dataset {name!r} has no episodes {missing} (it has {len(all_ids)} episodes)."
        )
    fps_value = settings.get("fps") or _minari_fps(dataset)
    if not fps_value:
        raise MotionDatasetError(
            f"cannot tell the control rate of Minari dataset {name!r} (its environment cannot be made here). "
            "Fix: pass --fps."
        )
    task_text = task if task is not None else name

    if not ep_indices:
        raise MotionDatasetError(f"Minari dataset {name!r} has no episodes to convert.")
    # Example observation (unbatched) for names and dims.
    first = next(iter(dataset.iterate_episodes([ep_indices[0]])))
    if isinstance(first.actions, dict):
        raise MotionDatasetError(
            f"Minari dataset {name!r}: dict actions are not supported; actions must be a Box."
        )

    def first_step(node):
        if isinstance(node, dict):
            return {k: first_step(v) for k, v in node.items()}
        return np.asarray(node)[0]

    example = first_step(first.observations)
    snames = obs_spec_names(example, sspec)
    features = {OBS_STATE: _feature(dtype, len(snames), snames)}
    if espec:
        enames = obs_spec_names(example, espec)
        features[OBS_ENV_STATE] = _feature(dtype, len(enames), enames)
    act0 = _as_2d(first.actions, f"Minari dataset {name!r} episode {first.id}", "actions")
    features[ACTION] = _feature(dtype, act0.shape[1], [f"action_{i}" for i in range(act0.shape[1])])

    def episodes_iter() -> Iterator[_Episode]:
        for ep in dataset.iterate_episodes(ep_indices):
            where = f"Minari dataset {name!r} episode {ep.id}"
            action = _as_2d(ep.actions, where, "actions")
            t = len(action)
            state = apply_obs_spec(ep.observations, sspec, batched=True)
            if len(state) == t + 1:
                state = state[:t]
            _check_episode(state, action, where, f"observations {sspec.text}", "actions", min_length)
            arrays = {OBS_STATE: state.astype(dtype), ACTION: action.astype(dtype)}
            if espec:
                env_state = apply_obs_spec(ep.observations, espec, batched=True)[:t]
                _check_finite(env_state, where, f"observations {espec.text}")
                arrays[OBS_ENV_STATE] = env_state.astype(dtype)
            yield _Episode(arrays=arrays, task=task_text, where=where)

    output = Path(output)
    repo_id = output_repo_id or _default_repo_id(output)
    with atomic_output(output, overwrite) as tmp:
        n = _write_episodes(
            tmp, repo_id, int(fps_value), features, episodes_iter(), settings.get("robot_type")
        )
    logger.info("Wrote %d episodes from Minari dataset %s to %s", n, name, output)
    return output.absolute()


# ---------------------------------------------------------------------------------------------------------
# from-lerobot
# ---------------------------------------------------------------------------------------------------------


def _lerobot_home() -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    env = os.environ.get("HF_LEROBOT_HOME")
    return Path(env).expanduser() if env else Path(HF_LEROBOT_HOME)


def resolve_lerobot_root(
    repo_id: str | None = None, root: str | Path | None = None, revision: str | None = None
) -> Path:
    """Folder of an existing LeRobotDataset holding ``meta/`` and the ``data/`` parquet files.

    ``root``: that folder. Otherwise ``repo_id`` is looked up as LeRobot does: ``$HF_LEROBOT_HOME/<repo_id>``,
    then the Hub snapshot cache ``$HF_LEROBOT_HOME/hub`` through ``huggingface_hub.snapshot_download``
    restricted to ``meta/`` and ``data/`` (never videos). With ``HF_HUB_OFFLINE=1`` only the cache is used.
    """
    if root is not None:
        root = Path(root)
        if not (root / "meta" / "info.json").is_file():
            raise MotionDatasetError(
                f"{root} is not a LeRobotDataset folder (no meta/info.json). Fix: pass the dataset's root "
                "folder (the one holding meta/ and data/), or --repo-id for a Hub dataset."
            )
        return root
    if not repo_id:
        raise MotionDatasetError("give the source dataset as --root FOLDER or --repo-id USER/NAME.")
    local = _lerobot_home() / repo_id
    if (local / "meta" / "info.json").is_file():
        return local
    from huggingface_hub import snapshot_download
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    rev = revision or CODEBASE_VERSION
    if revision is None:
        with contextlib.suppress(Exception):  # offline: keep the codebase version tag
            from lerobot.datasets.utils import get_safe_version

            rev = get_safe_version(repo_id, rev)
    try:
        snap = snapshot_download(
            repo_id,
            repo_type="dataset",
            revision=rev,
            cache_dir=_lerobot_home() / "hub",
            allow_patterns=["meta/*", "meta/**", "data/*", "data/**"],
        )
    except Exception as exc:
        raise MotionDatasetError(
            f"cannot find LeRobot dataset {repo_id!r} (revision {rev}) locally: not in {local} nor in the Hub "
            f"cache {_lerobot_home() / 'hub'} ({type(exc).__name__}: {exc}). Fix: download it once while "
            "online, or pass --root to a local copy."
        ) from exc
    snap = Path(snap)
    if not (snap / "meta" / "info.json").is_file():
        raise MotionDatasetError(f"the cached snapshot {snap} of {repo_id!r} has no meta/info.json.")
    return snap


@dataclass
class _ParquetOnlySource:
    """The attributes of a ``LeRobotDataset`` that ``dataset_tools.modify_features`` reads.

    Building a real ``LeRobotDataset`` would check that every video file is on disk (and try to download
    missing ones); the conversion only needs the metadata and the parquet files.
    """

    meta: Any
    root: Path
    repo_id: str
    image_transforms: Any = None
    delta_timestamps: Any = None
    tolerance_s: float = 1e-4


def _strip_episode_columns(root: Path, removed: Sequence[str]) -> None:
    """Drop per-episode metadata columns (``videos/<key>/...``, ``stats/<key>/...``) of removed features."""
    import pyarrow.parquet as pq

    prefixes = tuple(f"{kind}/{key}/" for key in removed for kind in ("videos", "stats"))
    if not prefixes:
        return
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path)
        drop = [c for c in table.column_names if c.startswith(prefixes)]
        if drop:
            pq.write_table(table.drop_columns(drop), path, compression="snappy")


def _copy_parquet_only(src_root: Path, dst_root: Path) -> None:
    dst_root.mkdir(parents=True)
    for sub in ("meta", "data"):
        shutil.copytree(src_root / sub, dst_root / sub)


def from_lerobot(
    output: str | Path,
    *,
    repo_id: str | None = None,
    root: str | Path | None = None,
    revision: str | None = None,
    keep: Sequence[str] = (),
    episodes: Sequence[int] | str | None = None,
    output_repo_id: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a motion-only copy of a LeRobotDataset: ``observation.state``, ``action``, bookkeeping, plus
    the non-camera features named in ``keep``; every camera and other feature is dropped. Statistics of the
    kept features are copied (per-episode and global), not recomputed. Only parquet and metadata are read.
    ``episodes`` keeps a subset (re-indexed from 0, with stats aggregated from the kept episodes).
    """
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.dataset_tools import delete_episodes, modify_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src_root = resolve_lerobot_root(repo_id, root, revision)
    src_repo = repo_id or f"local/{src_root.name}"
    output = Path(output)
    if output.absolute() == src_root.absolute() or src_root.absolute() in output.absolute().parents:
        raise MotionDatasetError(
            f"the output {output} must not be the source dataset {src_root} or inside it."
        )
    meta = LeRobotDatasetMetadata(src_repo, root=src_root)
    features = meta.features
    for key in (OBS_STATE, ACTION):
        if key not in features:
            raise MotionDatasetError(
                f"source dataset {src_root} has no '{key}' feature (features: {sorted(features)}). A motion "
                "prior needs proprioception and actions; convert the raw arrays with from-files instead."
            )
    for key in keep:
        if key not in features:
            raise MotionDatasetError(
                f"--keep {key}: not a feature of {src_root} (features: {sorted(features)})."
            )
        if features[key]["dtype"] in CAMERA_DTYPES:
            raise MotionDatasetError(
                f"--keep {key}: it is a camera ({features[key]['dtype']}); motion-only datasets have no cameras."
            )
    keep_set = {OBS_STATE, ACTION, *keep, *BOOKKEEPING_FEATURES}
    remove = [k for k in features if k not in keep_set]
    missing = []
    for ep_idx in range(meta.total_episodes):
        data_path = src_root / meta.get_data_file_path(ep_idx)
        if not data_path.is_file():
            missing.append(str(data_path))
    if missing:
        raise MotionDatasetError(
            f"source dataset {src_root} lacks {len(missing)} data parquet file(s), e.g. {missing[0]}. "
            "Fix: download the data/ folder (videos are not needed)."
        )
    subset = _parse_episode_list(episodes)
    if subset is not None:
        bad = sorted(set(subset) - set(range(meta.total_episodes)))
        if bad or not subset:
            raise MotionDatasetError(
                f"--episodes: {bad or subset} not in the {meta.total_episodes} episodes of {src_root}."
            )
    out_repo = output_repo_id or _default_repo_id(output)
    source = _ParquetOnlySource(meta=meta, root=src_root, repo_id=src_repo)

    with atomic_output(output, overwrite) as tmp:
        target = tmp.with_name(tmp.name + "-stage") if subset is not None else tmp
        if remove:
            modify_features(source, remove_features=remove, output_dir=target, repo_id=out_repo)
            _strip_episode_columns(target, remove)
        else:
            _copy_parquet_only(src_root, target)
        if subset is not None:
            to_delete = [i for i in range(meta.total_episodes) if i not in set(subset)]
            staged = LeRobotDataset(out_repo, root=target)
            if to_delete:
                delete_episodes(staged, to_delete, output_dir=tmp, repo_id=out_repo)
                shutil.rmtree(target)
            else:
                os.replace(target, tmp)
        check = LeRobotDataset(out_repo, root=tmp)
        leftover = [k for k, ft in check.meta.features.items() if ft["dtype"] in CAMERA_DTYPES]
        if leftover or (tmp / "videos").exists() or (tmp / "images").exists():
            raise RuntimeError(f"internal error: camera data left in the motion-only dataset: {leftover}")
    logger.info("Wrote motion-only dataset (%s removed) to %s", ", ".join(remove) or "nothing", output)
    return output.absolute()


# ---------------------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------------------


def _names(text: str | None) -> list[str] | None:
    return [t.strip() for t in text.split(",")] if text else None


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codig-motion-dataset",
        description="Write motion-only LeRobotDatasets (observation.state + action, no cameras).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--output", required=True, help="folder of the new dataset (must not exist)")
        p.add_argument("--output-repo-id", default=None, help="repo id stored in the dataset (local/<name>)")
        p.add_argument("--overwrite", action="store_true", help="replace an existing output dataset")
        p.add_argument("-v", "--verbose", action="store_true")

    p = sub.add_parser("from-lerobot", help="drop cameras and other features from a LeRobotDataset")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--root", help="local dataset folder (holding meta/ and data/)")
    src.add_argument("--repo-id", help="Hub dataset, from $HF_LEROBOT_HOME or the Hub cache")
    p.add_argument("--revision", default=None)
    p.add_argument(
        "--keep", action="append", default=[], help="extra non-camera feature to keep (repeatable)"
    )
    p.add_argument("--episodes", default=None, help="subset, e.g. 0,1,5-9")
    common(p)

    p = sub.add_parser("from-files", help="per-episode .npz/.npy/.csv files")
    p.add_argument("--input", required=True, help="folder with one file per episode")
    p.add_argument("--fps", required=True, type=int)
    p.add_argument("--state-key", default="state")
    p.add_argument("--action-key", default="action")
    p.add_argument("--state-names", default=None, help="comma-separated, one per state dim")
    p.add_argument("--action-names", default=None, help="comma-separated, one per action dim")
    p.add_argument("--task", default="", help="task string for files without a 'task' field")
    p.add_argument("--min-length", type=int, default=2)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--robot-type", default=None)
    common(p)

    p = sub.add_parser("from-minari", help="a local Minari dataset (no download)")
    msrc = p.add_mutually_exclusive_group(required=True)
    msrc.add_argument("--path", help="Minari dataset folder (the one holding data/)")
    msrc.add_argument("--dataset-id", help="e.g. D4RL/kitchen/complete-v2, under --minari-root")
    p.add_argument("--minari-root", default=None, help="datasets folder (default $MINARI_DATASETS_PATH)")
    p.add_argument("--preset", default=None, choices=("franka_kitchen",))
    p.add_argument("--state", default=None, help="spec of observation.state, e.g. 'observation[:9]'")
    p.add_argument("--env-state", default=None, help="spec of observation.environment_state ('' for none)")
    p.add_argument("--fps", type=int, default=None)
    p.add_argument("--task", default=None)
    p.add_argument("--episodes", default=None, help="subset, e.g. 0,1,5-9")
    p.add_argument("--min-length", type=int, default=2)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--robot-type", default=None)
    common(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        if args.command == "from-lerobot":
            out = from_lerobot(
                args.output,
                repo_id=args.repo_id,
                root=args.root,
                revision=args.revision,
                keep=args.keep,
                episodes=args.episodes,
                output_repo_id=args.output_repo_id,
                overwrite=args.overwrite,
            )
        elif args.command == "from-files":
            out = from_files(
                args.input,
                args.output,
                fps=args.fps,
                state_key=args.state_key,
                action_key=args.action_key,
                state_names=_names(args.state_names),
                action_names=_names(args.action_names),
                task=args.task,
                min_length=args.min_length,
                dtype=args.dtype,
                robot_type=args.robot_type,
                output_repo_id=args.output_repo_id,
                overwrite=args.overwrite,
            )
        else:
            out = from_minari(
                args.output,
                dataset_id=args.dataset_id,
                path=args.path,
                minari_root=args.minari_root,
                preset=args.preset,
                state_spec=args.state,
                env_state_spec=args.env_state,
                fps=args.fps,
                task=args.task,
                episodes=args.episodes,
                min_length=args.min_length,
                dtype=args.dtype,
                robot_type=args.robot_type,
                output_repo_id=args.output_repo_id,
                overwrite=args.overwrite,
            )
    except (MotionDatasetError, FileExistsError) as exc:
        print(f"codig-motion-dataset {args.command}: error: {exc}", file=sys.stderr)
        return 2
    print(describe_dataset(out))
    return 0


def describe_dataset(root: str | Path) -> str:
    """One-paragraph summary of a dataset folder (episodes, frames, fps, features)."""
    import json

    info = json.loads((Path(root) / "meta" / "info.json").read_text())
    feats = ", ".join(
        f"{k} {tuple(v['shape'])}" for k, v in info["features"].items() if k not in BOOKKEEPING_FEATURES
    )
    return (
        f"wrote {root}: {info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']} fps; "
        f"features: {feats}"
    )


if __name__ == "__main__":
    sys.exit(main())
