"""Checkpoints, shipped weights and their manifest.

A training run directory holds ``latest.pt`` and ``best.pt`` (model,
optimiser, step, RNG state: a run resumes exactly), ``log.csv`` and
``config.json``. Shipped weights are a plain file read with
``torch.load(weights_only=True)``: ``{"format", "policy", "state_dict"}``
(architecture and tensors only, no pickled code), with a JSON manifest beside
them (:func:`manifest_path`) that records how they were trained.
"""

from __future__ import annotations

import csv
import hashlib
import json
import platform
from dataclasses import dataclass
from pathlib import Path

import torch

from .config import PolicyConfig, RouterTrainConfig
from .policy import RoutingPolicy

__all__ = [
    "LOG_COLUMNS",
    "Checkpoint",
    "export_weights",
    "hardware",
    "load_checkpoint",
    "load_start",
    "load_weights",
    "manifest_path",
    "read_init",
    "read_log",
    "record_init",
    "save_checkpoint",
    "save_weights",
]

#: Columns of a run's ``log.csv``.
LOG_COLUMNS = ("step", "epoch", "train_reward", "val_reward", "wall_s", "lr")
#: Version tag of the shipped-weights file.
WEIGHTS_FORMAT = "uavplan-router-v1"
LATEST, BEST, LOG, CONFIG = "latest.pt", "best.pt", "log.csv", "config.json"
#: A fine-tuning run's record of the weights it started from (path and sha256), copied into the manifest.
INIT = "init.json"


def record_init(out_dir: Path, weights: str | Path) -> None:
    """Write ``out_dir/init.json``: the path and sha256 of the weights a fine-tuning run starts from."""
    (out_dir / INIT).write_text(json.dumps({"path": str(weights), "sha256": _sha256(Path(weights))}) + "\n")


def load_start(path: str | Path, loader, architecture, field: str, part: str, device):
    """The weights a fine-tuning run starts from: ``loader(path, device)``, refused when the file is
    missing (``FileNotFoundError``) or its architecture is not the run's ``architecture`` (``ValueError``);
    ``field`` and ``part`` name the config key and section in the messages."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{field} weights not found: {path}")
    start = loader(path, device)
    if start.config != architecture:
        raise ValueError(f"{field} {path} has another architecture than the run's '{part}'.")
    return start


def _start_manifest(init: dict) -> dict:
    """``{"manifest": ...}``: the manifest beside the weights a fine-tuning run started from, when it
    still describes them (same sha256), so that a manifest tells the whole training history; else ``{}``."""
    beside = manifest_path(init["path"])
    if not beside.is_file():
        return {}
    manifest = json.loads(beside.read_text())
    return {"manifest": manifest} if manifest.get("sha256") == init["sha256"] else {}


def read_init(run_dir: Path) -> dict | None:
    """The run's ``init.json`` (see :func:`record_init`), or ``None`` for a run from scratch."""
    path = Path(run_dir) / INIT
    return json.loads(path.read_text()) if path.exists() else None


@dataclass(frozen=True)
class Checkpoint:
    """Everything a run needs to resume: the state after ``step`` optimiser steps."""

    step: int
    wall_s: float
    best_val: float
    model: dict
    optimizer: dict
    torch_rng: torch.Tensor
    config: dict
    hardware: dict


def hardware(device: torch.device, world_size: int) -> dict:
    """What the run ran on: torch threads, platform, device, world size."""
    return {
        "torch": str(torch.__version__),
        "torch_threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "device": str(device) if device.type != "cuda" else torch.cuda.get_device_name(device),
        "world_size": world_size,
    }


def save_checkpoint(path: Path, checkpoint: Checkpoint) -> None:
    """Write atomically (to a temporary file, then rename), so a killed run leaves no half file."""
    tmp = path.with_suffix(".tmp")
    torch.save(checkpoint.__dict__, tmp)
    tmp.replace(path)


def load_checkpoint(path: Path) -> Checkpoint:
    """A checkpoint written by :func:`save_checkpoint` (``weights_only`` loading)."""
    return Checkpoint(**torch.load(path, map_location="cpu", weights_only=True))


def save_policy(policy, path: str | Path, fmt: str) -> Path:
    """Write a policy's architecture (``config_dict()``) and parameters, tagged ``fmt``, to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    torch.save({"format": fmt, "policy": policy.config_dict(), "state_dict": state}, path)
    return path


def load_policy_file(path: str | Path, policy_cls, fmt: str, what: str, device: torch.device | str = "cpu"):
    """A ``policy_cls`` in eval mode from a file of :func:`save_policy` tagged ``fmt``."""
    raw = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(raw, dict) or raw.get("format") != fmt:
        raise ValueError(f"{path} is not {what} weights file ({fmt}).")
    policy = policy_cls(PolicyConfig(**raw["policy"]))
    policy.load_state_dict(raw["state_dict"])
    return policy.to(device).eval()


def save_weights(policy: RoutingPolicy, path: str | Path) -> Path:
    """Write the router's architecture and parameters (no optimiser) to ``path``."""
    return save_policy(policy, path, WEIGHTS_FORMAT)


def load_weights(path: str | Path, device: torch.device | str = "cpu") -> RoutingPolicy:
    """A :class:`RoutingPolicy` in eval mode from a file of :func:`save_weights`."""
    return load_policy_file(path, RoutingPolicy, WEIGHTS_FORMAT, "a router", device)


def manifest_path(weights: str | Path) -> Path:
    """The manifest beside a weights file: ``router.pt`` -> ``router.manifest.json``."""
    weights = Path(weights)
    return weights.with_name(weights.stem + ".manifest.json")


def read_log(run_dir: Path) -> list[dict]:
    """The rows of a run's ``log.csv`` (numbers parsed; empty val_reward -> None)."""
    path = Path(run_dir) / LOG
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return [
            {k: (None if v == "" else int(v) if k in ("step",) else float(v)) for k, v in row.items()}
            for row in csv.DictReader(handle)
        ]


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def export_weights(run_dir: str | Path, weights: str | Path, which: str = "best") -> Path:
    """Write a run's ``best`` (or ``latest``) checkpoint as shipped weights plus its manifest.

    The manifest holds the training config, seed and data distribution, the
    step count and wall time, the hardware, the validation curve (from
    ``log.csv``), the final metrics and the sha256 of the weights file.
    Returns the manifest's path.
    """
    if which not in ("best", "latest"):
        raise ValueError("which must be 'best' or 'latest'.")
    run_dir = Path(run_dir)
    checkpoint = load_checkpoint(run_dir / (BEST if which == "best" else LATEST))
    config = RouterTrainConfig.from_saved(checkpoint.config)
    policy = RoutingPolicy(config.policy)
    policy.load_state_dict(checkpoint.model)
    weights = save_weights(policy, weights)
    rows = read_log(run_dir)
    curve = [{"step": r["step"], "val_reward": r["val_reward"]} for r in rows if r["val_reward"] is not None]
    trained = [r for r in rows if r["step"] <= checkpoint.step]
    manifest = {
        "weights": weights.name,
        "sha256": _sha256(weights),
        "checkpoint": which,
        "config": config.to_dict(),
        "seed": config.seed,
        "data_distribution": config.to_dict()["data"],
        "steps": checkpoint.step,
        "wall_s": round(checkpoint.wall_s, 1),
        "hardware": checkpoint.hardware,
        "validation_curve": curve,
        "final_metrics": {
            "best_val_reward": checkpoint.best_val,
            "train_reward": trained[-1]["train_reward"] if trained else None,
            "val_size": config.val_size,
            "val_seed": config.val_seed,
            "decoding": "greedy",
            "reward": "prize' - alpha' * length' (normalised frame, mean over the validation set)",
        },
    }
    if (init := read_init(run_dir)) is not None:
        manifest["init_weights"] = init | _start_manifest(init)
    path = manifest_path(weights)
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    return path
