"""Session control: start, stop, pause, resume, e-stop (always accepted), time mode, ball launches (rate-limited)."""
from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import JSONResponse

from cyboracket_console.api.deps import RuntimeDep, submit
from cyboracket_console.api.schemas import UNPROCESSABLE, Accepted, BackendRequest, LaunchRequest, StopRequest, TimeModeRequest
from cyboracket_console.api.security import Authorized
from cyboracket_console.runtime import commands as cmd

log = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["control"])

VERDICT_TIMEOUT_S = 2.0  # how long a route waits for the runtime's verdict before answering 202


def _answer(runtime, command, name: str, detail: dict | None = None):
    """Queue ``command`` and answer the runtime's verdict, not just the queueing.

    200 when the runtime applied it, 409 with its reason when it refused it (e-stop latched, no
    fresh robot state, launch queue full, a failed backend switch), 202 when no verdict came
    within VERDICT_TIMEOUT_S (the outcome then shows in /api/state: state and errors).
    """
    ticket = submit(runtime, command)
    detail = dict(detail or {})
    if ticket is None or not hasattr(ticket, "wait"):  # a runtime without verdicts (test fakes)
        return Accepted(command=name, detail=detail)
    if not ticket.wait(VERDICT_TIMEOUT_S):
        return JSONResponse(status_code=status.HTTP_202_ACCEPTED, content=Accepted(
            command=name, detail={**detail, "pending": True, "outcome": "see /api/state (state, errors)"}).model_dump())
    if not ticket.ok:
        raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=f"{name} refused: {ticket.detail}")
    return Accepted(command=name, detail={**detail, "verdict": ticket.detail})


_VERDICT_RESPONSES = {202: {"description": "queued; no verdict within the timeout (see /api/state)"},
                      409: {"description": "refused by the runtime, with the reason"}}  # fmt: skip


@router.post("/start", response_model=Accepted, responses=_VERDICT_RESPONSES)
def start(runtime: RuntimeDep, _: Authorized):
    return _answer(runtime, cmd.Start(), "start")


@router.post("/stop", response_model=Accepted)
def stop(runtime: RuntimeDep, _: Authorized, body: StopRequest | None = None) -> Accepted:
    submit(runtime, cmd.Stop(reason=(body or StopRequest()).reason))
    return Accepted(command="stop")


@router.post("/estop", response_model=Accepted)
def estop(runtime: RuntimeDep, _: Authorized, body: StopRequest | None = None) -> Accepted:
    """Emergency stop: never rate-limited, accepted in every session state."""
    reason = (body or StopRequest()).reason
    log.warning("e-stop requested through the API: %s", reason)
    submit(runtime, cmd.EStop(reason=reason))
    return Accepted(command="estop")


@router.post("/estop/clear", response_model=Accepted)
def clear_estop(runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.ClearEStop())
    return Accepted(command="clear_estop")


@router.post("/pause", response_model=Accepted)
def pause(runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.Pause())
    return Accepted(command="pause")


@router.post("/resume", response_model=Accepted)
def resume(runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.Resume())
    return Accepted(command="resume")


@router.post("/backend", response_model=Accepted, responses=_VERDICT_RESPONSES)
def switch_backend(body: BackendRequest, runtime: RuntimeDep, _: Authorized):
    """Safe-stop the session and switch to the simulation or a real G1 (the new backend starts idle)."""
    return _answer(runtime, cmd.SwitchBackend(**body.model_dump()), "backend", body.model_dump())


@router.post("/time_mode", response_model=Accepted)
def time_mode(body: TimeModeRequest, runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.SetTimeMode(realtime=body.realtime))
    return Accepted(command="time_mode", detail={"realtime": body.realtime})


@router.post("/launch", response_model=Accepted, responses=_VERDICT_RESPONSES)
def launch(body: LaunchRequest, request: Request, runtime: RuntimeDep, _: Authorized):
    problem = body.check_complete()
    if problem:
        raise HTTPException(status_code=UNPROCESSABLE, detail=problem)
    allowed, retry_s = request.app.state.launch_limiter.try_take()
    if not allowed:
        raise HTTPException(status_code=status.HTTP_429_TOO_MANY_REQUESTS,
                            detail=f"launch rate limit reached; retry in {retry_s:.1f} s",
                            headers={"Retry-After": str(max(1, round(retry_s)))})  # fmt: skip
    return _answer(runtime, cmd.Launch(**body.model_dump()), "launch", body.model_dump(exclude_none=True))
