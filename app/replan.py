"""Replanning: a new mission request from a parent mission's request and the fleet's state now.

:func:`replan_request` is pure: ``POST /missions/{id}/replan`` builds the new request with it and
then follows ``POST /plan``'s path (same checks, idempotency, queue and time budget).
"""

from __future__ import annotations

from pydantic import ValidationError

from .schemas import MissionCreate, ReplanCreate

__all__ = ["ReplanError", "replan_request"]


class ReplanError(ValueError):
    """A replan body that does not fit its parent mission: ``loc`` names the field."""

    def __init__(self, loc: tuple, message: str) -> None:
        super().__init__(message)
        self.loc = loc


def replan_request(parent: MissionCreate, body: ReplanCreate) -> MissionCreate:
    """The request that replans ``parent`` from the state in ``body``.

    * targets: the parent's, less ``served``, plus ``new_targets`` (ids new to the mission);
    * fleet: the UAVs of ``body.uavs`` in the parent's fleet order (every parent UAV is in
      ``uavs`` or ``dropped``, exactly once), each starting at its ``position`` with
      ``range_left_km`` and ``payload_left`` as range and capacity, ending at its end base;
    * everything else (depot, zones, margin, planner, weights, callback) as in the parent, the time
      budget ``body.time_budget_s`` when given.

    Raises :class:`ReplanError` (with ``loc``) when the body does not fit the parent.
    """
    fleet = {uav.id: uav for uav in parent.fleet}
    states = {state.id: state for state in body.uavs}
    for n, uav_id in enumerate(body.dropped):
        if uav_id not in fleet:
            raise ReplanError(("body", "dropped", n), f"UAV '{uav_id}' is not in the parent mission's fleet")
        if uav_id in states:
            raise ReplanError(("body", "dropped", n), f"UAV '{uav_id}' is both in uavs and dropped")
    for n, state in enumerate(body.uavs):
        if state.id not in fleet:
            raise ReplanError(("body", "uavs", n, "id"), f"UAV '{state.id}' is not in the parent mission's fleet")
    missing = [uav_id for uav_id in fleet if uav_id not in states and uav_id not in body.dropped]
    if missing:
        raise ReplanError(("body", "uavs"), f"UAV '{missing[0]}' is neither in uavs nor dropped")

    known = {target.id for target in parent.targets}
    for n, target_id in enumerate(body.served):
        if target_id not in known:
            raise ReplanError(("body", "served", n), f"target '{target_id}' is not in the parent mission")
    for n, target in enumerate(body.new_targets):
        if target.id in known:
            raise ReplanError(("body", "new_targets", n, "id"), f"target id '{target.id}' is in the parent already")
    served = set(body.served)

    request = parent.model_dump(mode="json")
    request["targets"] = [t.model_dump(mode="json") for t in parent.targets if t.id not in served]
    request["targets"] += [t.model_dump(mode="json") for t in body.new_targets]
    request["fleet"] = [
        {
            **uav.model_dump(mode="json"),
            "start": states[uav.id].position.model_dump(mode="json"),
            "end": end.model_dump(mode="json"),
            "range_km": states[uav.id].range_left_km,
            "capacity": states[uav.id].payload_left,
        }
        for uav, (_, end) in zip(parent.fleet, parent.bases(), strict=True)
        if uav.id in states
    ]
    if body.time_budget_s is not None:
        request["time_budget_s"] = body.time_budget_s
    try:
        return MissionCreate.model_validate(request)
    except ValidationError as exc:
        error = exc.errors()[0]
        raise ReplanError(("body", *error["loc"]), error["msg"]) from None
