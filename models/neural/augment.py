"""The 8 symmetries of the unit square: POMO's instance augmentation (Eq. (28)).

Each symmetry tau maps [0, 1]^2 onto itself and preserves every Euclidean
distance, so a route is exactly as long and as feasible in every augmented
copy; only the network's view of the sub-problem changes.
"""

from __future__ import annotations

import torch

from .features import SubproblemBatch

__all__ = ["NUM_SYMMETRIES", "augment", "symmetry"]

#: |F| of Eq. (28): 4 rotations x 2 reflections.
NUM_SYMMETRIES = 8


def symmetry(xy: torch.Tensor, index: int) -> torch.Tensor:
    """tau_index(xy) for index 0..7 (0 is the identity); ``xy`` is # [..., 2] in the unit square.

    The maps are (x, y), (1-x, y), (x, 1-y), (1-x, 1-y) and the same four
    with x and y swapped.
    """
    if not 0 <= index < NUM_SYMMETRIES:
        raise ValueError(f"index must lie in 0..{NUM_SYMMETRIES - 1}.")
    x, y = xy[..., 0], xy[..., 1]
    if index & 1:
        x = 1.0 - x
    if index & 2:
        y = 1.0 - y
    if index & 4:
        x, y = y, x
    return torch.stack([x, y], -1)


def augment(batch: SubproblemBatch, num_augmentations: int) -> SubproblemBatch:
    """Every sub-problem under the first ``num_augmentations`` symmetries.

    Row ``b * num_augmentations + a`` of the result is sub-problem b under
    symmetry a, so rewards reshape to # [batch, num_augmentations].
    """
    if not 1 <= num_augmentations <= NUM_SYMMETRIES:
        raise ValueError(f"num_augmentations must lie in 1..{NUM_SYMMETRIES}.")
    repeated = batch.repeat(num_augmentations)
    xy = repeated.xy.view(batch.size, num_augmentations, batch.num_nodes, 2)  # [batch, aug, n, 2]
    views = [symmetry(xy[:, a], a) for a in range(num_augmentations)]
    return repeated.with_xy(torch.stack(views, 1).view(-1, batch.num_nodes, 2))
