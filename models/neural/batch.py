"""What every batch of the neural models shares: a frozen dataclass of tensors, one row per element."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import Field, fields, replace
from typing import Any, ClassVar, Self

import torch

__all__ = ["TensorBatch"]


class TensorBatch:
    """Mixin of a frozen dataclass whose every field is a tensor with the batch as its first dimension.

    The dataclass must hold an ``xy`` field (# [batch, n, 2]); :attr:`size` reads its rows.
    """

    xy: torch.Tensor
    # Set by @dataclass on each subclass; declared so that type checkers take a batch for a dataclass.
    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    @property
    def size(self) -> int:
        """Number of rows (sub-problems, missions or rollouts) in the batch."""
        return self.xy.shape[0]

    def map(self, change: Callable[[torch.Tensor], torch.Tensor]) -> Self:
        """The batch with ``change`` applied to every field."""
        return replace(self, **{f.name: change(getattr(self, f.name)) for f in fields(self)})

    def to(self, device: torch.device | str) -> Self:
        """The batch on ``device``."""
        return self.map(lambda tensor: tensor.to(device))
