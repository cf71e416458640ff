"""Local search: every move and its delta evaluation, written once (issue 29).

The deltas, over many moves at once: :mod:`.two_opt` reverses a stretch of a route
(:func:`reversal_deltas`); :mod:`.insertion` puts a target on a leg or takes a stop off, untimed
(:func:`insertion_deltas` over targets x legs, :func:`removal_deltas`, both through the one
:func:`detour`, which torch tensors take too); the one insertion evaluator of a timed route is
:func:`models.timing.insertion_table`.

The searches built on them: :mod:`.polish` (route polishing of any plan) with its moves
(:mod:`.moves`: 2-opt, or-opt, insert, swap, remove), their time checks (:mod:`.timed`) and the state
they keep (:mod:`.state`); :mod:`.relocate`, the moves in the exact decayed J of a timed plan. The
planners' own searches (``models.planners.alns_router``, ``models.planners.insertion``,
``models.planners.exchange``) and the allocation environment (``models.neural.alloc_env``) ask the
deltas here. Only the deltas are imported with the package; the searches are imported by name
(``from models.search.polish import polish_plan``)."""

from .insertion import detour, insertion_deltas, removal_deltas
from .two_opt import reversal_deltas

__all__ = ["detour", "insertion_deltas", "removal_deltas", "reversal_deltas"]
