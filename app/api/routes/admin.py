"""POST /admin/retrain and GET /admin/training-runs/{id} (bearer token: ADMIN_TOKEN)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status
from fastapi.exceptions import RequestValidationError

from ... import crud
from ...schemas import RetrainCreate, TrainingRunPublic
from ...tables import TrainingRun
from ..deps import AdminDep, SessionDep, SettingsDep

router = APIRouter(prefix="/admin", tags=["admin"], dependencies=[AdminDep])


@router.post("/retrain", status_code=status.HTTP_202_ACCEPTED, response_model=TrainingRunPublic)
def retrain(body: RetrainCreate, session: SessionDep, settings: SettingsDep, response: Response) -> TrainingRunPublic:
    """Queue a training run of the router or (``model: "c-act"``) of the allocator; a worker trains,
    validates and registers a new model version, active only if it validates at least as well."""
    if body.steps > settings.max_train_steps:
        raise RequestValidationError(
            [
                {
                    "type": "value_error",
                    "loc": ("body", "steps"),
                    "msg": f"at most {settings.max_train_steps} steps are allowed",
                    "input": body.steps,
                }
            ]
        )
    run = crud.create_training_run(session, body.model, body.model_dump())
    response.headers["Location"] = f"/admin/training-runs/{run.id}"
    return TrainingRunPublic.model_validate(run, from_attributes=True)


@router.get("/training-runs/{run_id}", response_model=TrainingRunPublic, responses={404: {"description": "Not found"}})
def read_training_run(run_id: int, session: SessionDep) -> TrainingRunPublic:
    """A training run's status and progress (step, steps, validation reward)."""
    session.rollback()
    run = session.get(TrainingRun, run_id)
    if run is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "Training run not found")
    return TrainingRunPublic.model_validate(run, from_attributes=True)
