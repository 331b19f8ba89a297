"""Session control: start, stop, pause, resume, e-stop (always accepted), time mode, ball launches (rate-limited)."""
from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Request, status

from cyboracket_console.api.deps import RuntimeDep, submit
from cyboracket_console.api.schemas import UNPROCESSABLE, Accepted, BackendRequest, LaunchRequest, StopRequest, TimeModeRequest
from cyboracket_console.api.security import Authorized
from cyboracket_console.runtime import commands as cmd

log = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["control"])


@router.post("/start", response_model=Accepted)
def start(runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.Start())
    return Accepted(command="start")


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


@router.post("/backend", response_model=Accepted)
def switch_backend(body: BackendRequest, runtime: RuntimeDep, _: Authorized) -> Accepted:
    """Safe-stop the session and switch to the simulation or a real G1 (the new backend starts idle)."""
    submit(runtime, cmd.SwitchBackend(**body.model_dump()))
    return Accepted(command="backend", detail=body.model_dump())


@router.post("/time_mode", response_model=Accepted)
def time_mode(body: TimeModeRequest, runtime: RuntimeDep, _: Authorized) -> Accepted:
    submit(runtime, cmd.SetTimeMode(realtime=body.realtime))
    return Accepted(command="time_mode", detail={"realtime": body.realtime})


@router.post("/launch", response_model=Accepted)
def launch(body: LaunchRequest, request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    problem = body.check_complete()
    if problem:
        raise HTTPException(status_code=UNPROCESSABLE, detail=problem)
    allowed, retry_s = request.app.state.launch_limiter.try_take()
    if not allowed:
        raise HTTPException(status_code=status.HTTP_429_TOO_MANY_REQUESTS,
                            detail=f"launch rate limit reached; retry in {retry_s:.1f} s",
                            headers={"Retry-After": str(max(1, round(retry_s)))})  # fmt: skip
    command = cmd.Launch(**body.model_dump())
    submit(runtime, command)
    return Accepted(command="launch", detail=body.model_dump(exclude_none=True))
