"""The learned lower level: a Transformer routing policy trained with POMO (Sections 4.1, 4.3, 4.5).

The only package of the project that imports torch; planners and the CLI
import it lazily. Pieces, one idea each:

* :mod:`.config` -- validated dataclasses, 1:1 with ``configs/router*.json``;
* :mod:`.features` -- sub-problems and their normalised, padded tensor form;
* :mod:`.subproblems` -- the training distribution (seeded);
* :mod:`.env` -- batched dynamics, feasibility mask and reward;
* :mod:`.augment` -- the 8 symmetries of the unit square (Eq. (28));
* :mod:`.policy` -- encoder and glimpse decoder (Eq. (11)-(18), (25)-(27));
* :mod:`.decode` -- the decode loop and its strategies (greedy, sampling, POMO's best-of);
* :mod:`.train` -- POMO training (Eq. (34)), checkpoints, torch.distributed;
* :mod:`.checkpoint` -- checkpoints, shipped weights and their manifest;
* :mod:`.router` -- inference: ``TransformerRouter`` and ``route_subproblems``.
"""

from .checkpoint import export_weights, load_weights, manifest_path, save_weights
from .config import PolicyConfig, RouterTrainConfig, SubproblemConfig, load_config
from .features import Subproblem
from .policy import RoutingPolicy
from .router import DEFAULT_WEIGHTS, RoutedSubproblem, TransformerRouter, load_policy, route_subproblems
from .train import TrainResult, train_router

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
