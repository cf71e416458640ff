"""File formats of the neural models: shipped weights and a training run's checkpoints.

Shipped weights are a plain file read with ``torch.load(weights_only=True)``:
``{"format", "policy", "state_dict"}`` (architecture and tensors only, no
pickled code), with a JSON manifest beside them (:func:`manifest_path`) that
records how they were trained (:func:`.training.rundir.export_run`). A
checkpoint (:class:`Checkpoint`, ``latest.pt`` / ``best.pt`` of a run folder)
holds everything a run needs to resume exactly. Inference needs only this
module; nothing here imports the trainers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from .config import PolicyConfig
from .policy import RoutingPolicy

__all__ = [
    "Checkpoint",
    "blend_weights",
    "load_checkpoint",
    "load_policy_file",
    "load_weights",
    "manifest_path",
    "save_checkpoint",
    "save_policy",
    "save_weights",
]

#: Version tag of the shipped-weights file.
WEIGHTS_FORMAT = "uavplan-router-v1"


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


def blend_weights(
    start: str | Path,
    trained: str | Path,
    share: float,
    out: str | Path,
    load: Callable[..., torch.nn.Module] | None = None,
    save: Callable[..., Path] | None = None,
) -> Path:
    """Write to ``out`` the network ``start + share * (trained - start)``, parameter by parameter.

    Weight-space ensembling of a fine-tuned model with the one it started from (WiSE-FT,
    Wortsman et al., CVPR 2022): ``share`` 1 is the fine-tuned network, 0 the start; in between it
    keeps much of the fine-tuning's gain on the new data and much of the start's score on the old.
    Both files must hold the same architecture. ``load`` and ``save`` read and write the files
    (default: a router's, :func:`load_weights` and :func:`save_weights`; an allocator's are
    :func:`.allocator.load_allocator_weights` and :func:`.allocator.save_allocator_weights`).
    """
    if not 0.0 <= share <= 1.0:
        raise ValueError("share must lie in [0, 1].")
    read: Callable[..., torch.nn.Module] = load or load_weights
    write: Callable[..., Path] = save or save_weights
    base, tuned = read(start), read(trained)
    if base.config != tuned.config:
        raise ValueError(f"{start} and {trained} hold different architectures.")
    ends = base.state_dict(), tuned.state_dict()
    base.load_state_dict(
        {key: a + share * (ends[1][key] - a) if a.is_floating_point() else a for key, a in ends[0].items()}
    )
    return write(base, out)


def manifest_path(weights: str | Path) -> Path:
    """The manifest beside a weights file: ``router.pt`` -> ``router.manifest.json``."""
    weights = Path(weights)
    return weights.with_name(weights.stem + ".manifest.json")
