"""Run folders: what train writes and evaluate, study and report read.

A run folder ``runs/{env}__{method}__{seed}__{time}/`` holds:

| file                 | content                                                             |
|----------------------|---------------------------------------------------------------------|
| ``config.yaml``      | the resolved ``TrainConfig`` and hyperparameters, package versions  |
| ``command.txt``      | the exact command line                                              |
| ``tb/``              | TensorBoard logs (incl. ``train/kl_target``, the adaptive delta)    |
| ``episodes.csv``     | one row per training episode: step, reward, length, success, path  |
| ``checkpoints/``     | atomic checkpoints (model, VecNormalize, exact-resume state) and ``latest.json`` |
| ``model.zip``, ``vecnormalize.pkl`` | the final policy and its observation statistics      |
| ``convergence.json`` | steps to convergence (see ``jedp.runs.convergence``)                |
| ``summary.json``     | steps, wall time and throughput                                     |
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import pickle
import platform
import shlex
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from jedp.methods import get_method
from jedp.runs.config import LEGACY_ROLLOUT, TrainConfig

EPISODE_FIELDS = ("step", "episode", "reward", "length", "success", "path_mm", "probe_path_mm", "distance_mm", "wall_s")


# ---------------------------------------------------------------------------------------------- files
def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write ``data`` (text or bytes) so that a kill, a full disk or a read-only folder leaves either the old
    file or the new one, never half: a temp file beside it, fsync, rename. A failed write removes the temp
    file and raises ``OSError`` naming the file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    raw = data if isinstance(data, bytes) else data.encode()
    try:
        with tmp.open("wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, f"{path}: cannot be written ({exc.strerror or exc})") from None


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: does not exist ({what})") from None
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ValueError(f"{path}: {what} that cannot be read ({why})") from None


def read_json(path: str | Path, what: str = "file") -> Any:
    """A JSON file's content; one-line errors naming the file (and ``what`` it should be, e.g. "study
    state") for a missing, unreadable or corrupt one."""
    path = Path(path)
    text = _read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupt {what}, not valid JSON ({exc.msg} at line {exc.lineno})") from None


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """A YAML file's content; one-line errors naming the file (and ``what`` it should be) for a missing,
    unreadable or corrupt one."""
    path = Path(path)
    text = _read_text(path, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{path}: corrupt {what}, not valid YAML ({first})") from None


def run_name(cfg: TrainConfig) -> str:
    return f"{cfg.env_id.replace('/', '-')}__{cfg.method}__{cfg.seed}__{int(time.time())}"


def versions() -> dict[str, str]:
    import importlib.metadata

    import gymnasium as gym
    import mujoco
    import stable_baselines3
    import torch

    import jedp
    from jedp.runs.machine import machine_info

    try:
        contrib = importlib.metadata.version("sb3-contrib")
    except importlib.metadata.PackageNotFoundError:
        contrib = "not installed"
    machine = machine_info()
    return {
        "jedp": jedp.__version__,
        "mujoco": mujoco.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "sb3_contrib": contrib,
        "torch": str(torch.__version__),
        "numpy": machine["numpy"],
        "gymnasium": gym.__version__,
        "python": platform.python_version(),
        "machine": f"{platform.platform()} ({os.cpu_count()} CPUs)",
        # What decides a run's last bits (jedp.runs.machine.NUMERICS_KEYS) beside the libraries above.
        "cpu": machine["cpu"],
        "cpu_features": machine["cpu_features"],
        "cores": machine["cores"],
    }


def create_run_dir(cfg: TrainConfig, hyperparams: dict, argv: list[str] | None) -> Path:
    """A new run folder with its resolved config and the command that made it."""
    run_dir = Path(cfg.out) / run_name(cfg)
    while run_dir.exists():  # two runs started within the same second
        time.sleep(1.0)
        run_dir = Path(cfg.out) / run_name(cfg)
    run_dir.mkdir(parents=True)
    resolved = {
        "train": jsonable(dataclasses.asdict(cfg)),
        "hyperparams": jsonable(hyperparams),
        "versions": versions(),
    }
    write_atomic(run_dir / "command.txt", shlex.join(argv or sys.argv) + "\n")
    # config.yaml last: its presence is what marks a folder as a run (and a study as having started it).
    write_atomic(run_dir / "config.yaml", yaml.safe_dump(resolved, sort_keys=False))
    return run_dir


def check_run_folder(run_dir: str | Path) -> Path:
    """``run_dir`` as a path, with a one-line error when it does not exist or is not a folder."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise FileNotFoundError(f"{run_dir}: does not exist (give a training run folder)")
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: is not a folder (give a training run folder)")
    return run_dir


def check_trained_run(run_dir: str | Path, model: str = "model.zip") -> Path:
    """A finished training run's folder, with a one-line error where it is missing, not a folder or has no model."""
    run_dir = check_run_folder(run_dir)
    if not (run_dir / model).is_file():
        raise FileNotFoundError(f"{run_dir}: has no {model} (not a finished training run)")
    return run_dir


def _run_config_raw(run_dir: str | Path) -> dict[str, Any]:
    path = check_run_folder(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: is not a run folder (no config.yaml)")
    raw = read_yaml(path, "run config")
    if not isinstance(raw, dict) or not isinstance(raw.get("train"), dict):
        raise ValueError(f"{path}: not a run config (no 'train' section)")
    return raw


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The run's ``TrainConfig``; a config from before ``rollout="auto"`` (no ``rollout``) trained lockstep."""
    raw = _run_config_raw(run_dir)
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    train = {"rollout": LEGACY_ROLLOUT, **raw["train"]}
    try:
        return TrainConfig(**{k: v for k, v in train.items() if k in names})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{Path(run_dir) / 'config.yaml'}: {exc}") from None


def update_config_steps(run_dir: Path, steps: int) -> None:
    raw = _run_config_raw(run_dir)
    raw["train"]["steps"] = steps
    write_atomic(Path(run_dir) / "config.yaml", yaml.safe_dump(raw, sort_keys=False))


def read_summary(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / "summary.json"
    return read_json(path, "run summary") if path.exists() else {}


def jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, type):
        return f"{obj.__module__}.{obj.__name__}"
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, str):
        return str(obj)
    return obj


# ---------------------------------------------------------------------------------------------- episodes
def read_episodes(path: str | Path) -> list[dict[str, float]]:
    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def truncate_episodes(path: Path, max_step: int) -> int:
    """Drop rows logged after ``max_step`` (they belong to progress a resumed run will redo)."""
    rows = [r for r in read_episodes(path) if r["step"] <= max_step]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EPISODE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (int(r[k]) if k in ("step", "episode", "length") else r[k]) for k in EPISODE_FIELDS})
    os.replace(tmp, path)
    return len(rows)


def purge_tensorboard(tb_dir: Path, max_step: int) -> int:
    """Drop TensorBoard records logged after ``max_step`` (a resumed run logs those steps again).

    Each event file is rewritten without them and replaced atomically. Returns how many were dropped.
    """
    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.summary.writer.record_writer import RecordWriter

    dropped = 0
    for path in sorted(Path(tb_dir).glob("**/events.out.tfevents.*")):
        records = list(RawEventFileLoader(str(path)).Load())
        keep = [r for r in records if Event.FromString(r).step <= max_step]
        if len(keep) == len(records):
            continue
        dropped += len(records) - len(keep)
        tmp = path.with_name(f".{path.name}.tmp")
        with tmp.open("wb") as fh:
            writer = RecordWriter(fh)
            for r in keep:
                writer.write(r)
        os.replace(tmp, path)
    return dropped


def write_convergence(run_dir: Path) -> dict:
    from jedp.runs.convergence import detect_convergence

    rows = read_episodes(Path(run_dir) / "episodes.csv")
    steps = np.array([r["step"] for r in rows])
    out = {
        "episode_reward": detect_convergence(steps, np.array([r["reward"] for r in rows])).to_dict(),
        "success_rate": detect_convergence(
            steps, np.array([r["success"] for r in rows]), metric="success_rate"
        ).to_dict(),
    }
    write_atomic(Path(run_dir) / "convergence.json", json.dumps(out, indent=1))
    return out


# ---------------------------------------------------------------------------------------------- checkpoints
def latest_checkpoint(run_dir: Path) -> tuple[Path, dict] | None:
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    meta = read_json(pointer, "checkpoint pointer")
    if not isinstance(meta, dict) or "checkpoint" not in meta:
        raise ValueError(f"{pointer}: not a checkpoint pointer (no 'checkpoint' entry)")
    return pointer.parent / meta["checkpoint"], meta


# ---------------------------------------------------------------------------------------------- compatibility
def check_finetune_compatible(src: Path, src_cfg: TrainConfig, cfg: TrainConfig) -> None:
    """Refuse to fine-tune a model whose observation differs from the new run's, naming settings and sizes."""
    old, new = get_method(src_cfg.method), get_method(cfg.method)
    policy = lambda m: m.algorithm.rsplit(".", 1)[-1] + (f" {m.policy}" if m.policy else "")
    if (old.algorithm, old.policy) != (new.algorithm, new.policy):
        raise ValueError(
            f"{src} was trained with --method {old.name} ({old.label}: {policy(old)}) but this run uses "
            f"--method {new.name} ({new.label}: {policy(new)}): fine-tune with --method {old.name}"
        )
    a, b = old.observation_flags(src_cfg.jacobian), new.observation_flags(cfg.jacobian)
    if a != b:
        raise ValueError(
            f"{src} was trained with {a} ({old.observation_dim(src_cfg.jacobian)}-D observations) but this run "
            f"uses {b} ({new.observation_dim(cfg.jacobian)}-D): fine-tune with the same settings as the model "
            "was trained with"
        )


def check_observation_compatible(model_shape: tuple[int, ...], env_shape: tuple[int, ...], source: str) -> None:
    """Raise a clear error when a saved policy and an env disagree on the observation size."""
    if tuple(model_shape) != tuple(env_shape):
        raise ValueError(
            f"the model in {source} expects {model_shape[0]}-D observations but this environment gives "
            f"{env_shape[0]}-D: train/fine-tune/evaluate with the same --method and --features as the model "
            "was trained with"
        )


# ---------------------------------------------------------------------------------------------- loading
def load_vecnormalize(path: Path, venv):
    """``VecNormalize.load`` with a one-line error for a truncated or corrupt file."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        return VecNormalize.load(str(path), venv)
    except Exception as exc:  # unpickling corrupt bytes can raise almost anything
        raise ValueError(f"{path}: truncated or corrupt ({one_line(exc)})") from None


def load_normalization(path: Path):
    """The saved VecNormalize object (without an env) for evaluation, or None when there is none."""
    if not path.exists():
        return None
    try:
        with path.open("rb") as fh:
            return pickle.load(fh)
    except Exception as exc:  # unpickling corrupt bytes can raise almost anything
        raise ValueError(f"{path}: truncated or corrupt ({one_line(exc)})") from None


def one_line(exc: BaseException) -> str:
    """An exception as one short line: its type and the first line of its message."""
    first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
    first = first.removeprefix("Error: ").removeprefix("error: ")
    return f"{type(exc).__name__}: {first[:200]}" if first else type(exc).__name__


def load_model(run_dir: Path, method: str | None = None, path: Path | None = None, **kwargs):
    """A run's saved model (``model.zip`` or ``path``), loaded with its method's algorithm; a one-line error
    naming the file for a missing folder or model, or a model that is truncated or corrupt."""
    run_dir = check_run_folder(run_dir) if path else check_trained_run(run_dir)
    method = method or load_run_config(run_dir).method
    path = path or run_dir / "model.zip"
    if not path.exists():
        raise FileNotFoundError(f"{path}: does not exist")
    with _readable_model(path):
        return get_method(method).load(path, **kwargs)


def load_model_data(path: Path) -> dict[str, Any]:
    """The saved model's data (spaces, hyperparameters) without building it, guarded as ``load_model``."""
    from stable_baselines3.common.save_util import load_from_zip_file

    with _readable_model(path):
        return load_from_zip_file(path, device="cpu")[0]


@contextlib.contextmanager
def _readable_model(path: Path) -> Iterator[None]:
    """Turn what SB3 and torch raise for a corrupt ``model.zip`` into one line naming it."""
    try:
        yield
    except ValueError as exc:
        if "zip-file" not in str(exc):
            raise  # SB3's own checks (e.g. observation spaces that do not match) say what is wrong
        raise ValueError(f"{path}: not a model (not a zip file)") from None
    except pickle.UnpicklingError:
        # torch's weights-only unpickler met something other than tensors (its message advises
        # weights_only=False, which would run the file's code: not advice to pass on).
        raise ValueError(f"{path}: corrupt model (its policy weights do not unpickle as plain tensors)") from None
    except (zipfile.BadZipFile, EOFError, KeyError, RuntimeError, AttributeError) as exc:
        # A zip whose members are cut or garbled: torch's zip reader and SB3's JSON parts raise their own kinds.
        raise ValueError(f"{path}: truncated or corrupt model ({one_line(exc)})") from None
