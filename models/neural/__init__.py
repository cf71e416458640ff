"""The learned levels: a Transformer router (POMO) and allocator (C-ACT) with MCTS (Sections 4.1-4.5).

The only package of the project that imports torch; planners and the CLI
import it lazily. Inference (routing, allocation, MCTS) imports nothing of
training: the trainers and their framework load only when asked for
(``train_router`` and ``TrainResult`` here are looked up on first use).
Pieces, one idea each:

* :mod:`.config`, :mod:`.cact_config` -- validated dataclasses, 1:1 with ``configs/*.json``;
* :mod:`.features` -- sub-problems and their normalised, padded tensor form;
* :mod:`.subproblems` -- the training distribution (seeded);
* :mod:`.env` -- batched dynamics, feasibility mask and reward;
* :mod:`.augment` -- the 8 symmetries of the unit square (Eq. (28));
* :mod:`.policy` -- encoder and glimpse decoder (Eq. (11)-(18), (25)-(27));
* :mod:`.decode` -- the decode loop and its strategies (greedy, sampling, POMO's best-of);
* :mod:`.device` -- which torch device a model runs on;
* :mod:`.checkpoint` -- shipped weights files and run checkpoints;
* :mod:`.router` -- inference: ``TransformerRouter`` and ``route_subproblems``;
* :mod:`.alloc_env`, :mod:`.allocator`, :mod:`.alloc_reward`, :mod:`.mcts`,
  :mod:`.alloc_planners` -- the allocator, its value and the MCTS planners;
* training: :mod:`.training` (run loop, run folder, REINFORCE and baselines),
  :mod:`.train` (the router, POMO, Eq. (34)), :mod:`.cact` (the allocator, C-ACT, Algorithm 1).
"""

from __future__ import annotations

import importlib
from typing import Any

from .checkpoint import load_weights, manifest_path, save_weights
from .config import PolicyConfig, RouterTrainConfig, SubproblemConfig, load_config
from .features import Subproblem
from .policy import RoutingPolicy
from .router import DEFAULT_WEIGHTS, RoutedSubproblem, TransformerRouter, load_policy, route_subproblems

__all__ = [
    "DEFAULT_WEIGHTS",
    "PolicyConfig",
    "RoutedSubproblem",
    "RouterTrainConfig",
    "RoutingPolicy",
    "Subproblem",
    "SubproblemConfig",
    "TrainResult",
    "TransformerRouter",
    "export_weights",
    "load_config",
    "load_policy",
    "load_weights",
    "manifest_path",
    "route_subproblems",
    "save_weights",
    "train_router",
]

#: Names of the training side, imported from :mod:`.train` on first use only.
_TRAINING = frozenset({"TrainResult", "export_weights", "train_router"})


def __getattr__(name: str) -> Any:
    if name in _TRAINING:
        return getattr(importlib.import_module(".train", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
