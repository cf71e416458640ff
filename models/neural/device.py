"""Which torch device a model runs on: the one choice every inference and training entry point makes."""

from __future__ import annotations

import torch

__all__ = ["resolve_device"]


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> CUDA (the process's local GPU) when available, else CPU; ``cuda`` without CUDA raises."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("device 'cuda' asked for, but CUDA is not available.")
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    return torch.device("cpu")
