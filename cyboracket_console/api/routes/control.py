"""Session control: start, stop, pause, resume, e-stop (always accepted), time mode, ball launches (rate-limited)."""
from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import JSONResponse

from cyboracket_console.api.deps import RuntimeDep, submit
from cyboracket_console.api.routes.audit import audit
from cyboracket_console.api.schemas import UNPROCESSABLE, Accepted, BackendRequest, LaunchRequest, StopRequest, TimeModeRequest
from cyboracket_console.api.security import Authorized
from cyboracket_console.runtime import commands as cmd
from cyboracket_console.runtime.snapshot import SessionState

log = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["control"])

VERDICT_TIMEOUT_S = 2.0  # how long a route waits for the runtime's verdict before answering 202
# Session states in which a launch is refused (409): the robot does not play, so the ball would fly
# unanswered; Start first. (IDLE and PAUSED accept launches: they wait in the ball machine's queue.)
LAUNCH_REFUSED_STATES = (SessionState.STOPPED, SessionState.ESTOPPED, SessionState.FAULT)


def _answer(request: Request, runtime, command, name: str, detail: dict | None = None):
    """Queue ``command`` and answer the runtime's verdict, not just the queueing.

    200 when the runtime applied it, 409 with its reason when it refused it (e-stop latched, no
    fresh robot state, launch queue full, a failed backend switch), 202 when no verdict came
    within VERDICT_TIMEOUT_S (the outcome then shows in /api/state: state and errors).
    """
    detail = dict(detail or {})
    ticket = _submit_audited(request, runtime, command, name, detail)
    if ticket is None or not hasattr(ticket, "wait"):  # a runtime without verdicts (test fakes)
        audit(request, name, "accepted", **detail)
        return Accepted(command=name, detail=detail)
    if not ticket.wait(VERDICT_TIMEOUT_S):
        audit(request, name, "pending", **detail)
        return JSONResponse(status_code=status.HTTP_202_ACCEPTED, content=Accepted(
            command=name, detail={**detail, "pending": True, "outcome": "see /api/state (state, errors)"}).model_dump())
    if not ticket.ok:
        audit(request, name, f"refused: {ticket.detail}", **detail)
        raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=f"{name} refused: {ticket.detail}")
    audit(request, name, "accepted", **detail)
    return Accepted(command=name, detail={**detail, "verdict": ticket.detail})


def _submit_audited(request: Request, runtime, command, name: str, detail: dict | None = None):
    """submit() that audits a refusal at submit time (422/409) before passing it on."""
    try:
        return submit(runtime, command)
    except HTTPException as exc:
        audit(request, name, f"refused: {exc.detail}", **(detail or {}))
        raise


def _fire(request: Request, runtime, command, name: str, detail: dict | None = None) -> Accepted:
    """Queue a command without waiting for a verdict (stop, e-stop, pause...), audited."""
    _submit_audited(request, runtime, command, name, detail)
    audit(request, name, "accepted", **(detail or {}))
    return Accepted(command=name, detail=dict(detail or {}))


_VERDICT_RESPONSES = {202: {"description": "queued; no verdict within the timeout (see /api/state)"},
                      409: {"description": "refused by the runtime, with the reason"}}  # fmt: skip


@router.post("/start", response_model=Accepted, responses=_VERDICT_RESPONSES)
def start(request: Request, runtime: RuntimeDep, _: Authorized):
    return _answer(request, runtime, cmd.Start(), "start")


@router.post("/stop", response_model=Accepted)
def stop(request: Request, runtime: RuntimeDep, _: Authorized, body: StopRequest | None = None) -> Accepted:
    reason = (body or StopRequest()).reason
    return _fire(request, runtime, cmd.Stop(reason=reason), "stop", {"reason": reason})


@router.post("/estop", response_model=Accepted)
def estop(request: Request, runtime: RuntimeDep, _: Authorized, body: StopRequest | None = None) -> Accepted:
    """Emergency stop: never rate-limited, accepted in every session state."""
    reason = (body or StopRequest()).reason
    log.warning("e-stop requested through the API: %s", reason)
    return _fire(request, runtime, cmd.EStop(reason=reason), "estop", {"reason": reason})


@router.post("/estop/clear", response_model=Accepted)
def clear_estop(request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    return _fire(request, runtime, cmd.ClearEStop(), "clear_estop")


@router.post("/pause", response_model=Accepted)
def pause(request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    return _fire(request, runtime, cmd.Pause(), "pause")


@router.post("/resume", response_model=Accepted)
def resume(request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    return _fire(request, runtime, cmd.Resume(), "resume")


@router.post("/backend", response_model=Accepted, responses=_VERDICT_RESPONSES)
def switch_backend(body: BackendRequest, request: Request, runtime: RuntimeDep, _: Authorized):
    """Safe-stop the session and switch to the simulation or a real G1 (the new backend starts idle)."""
    return _answer(request, runtime, cmd.SwitchBackend(**body.model_dump()), "backend", body.model_dump())


@router.post("/time_mode", response_model=Accepted)
def time_mode(body: TimeModeRequest, request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    return _fire(request, runtime, cmd.SetTimeMode(realtime=body.realtime), "time_mode", {"realtime": body.realtime})


@router.post("/launch", response_model=Accepted, responses=_VERDICT_RESPONSES)
def launch(body: LaunchRequest, request: Request, runtime: RuntimeDep, _: Authorized):
    """Launch balls. Refused with 409 and the reason while the session is stopped, e-stopped or
    faulted (nobody would play them: press Start first); 429 beyond the rate limit."""
    detail = body.model_dump(exclude_none=True)
    problem = body.check_complete()
    if problem:
        audit(request, "launch", f"refused: {problem}", **detail)
        raise HTTPException(status_code=UNPROCESSABLE, detail=problem)
    state = runtime.snapshot().state
    if state in LAUNCH_REFUSED_STATES:
        reason = f"launch refused: the session is {state.value}; press Start first"
        audit(request, "launch", f"refused: session {state.value}", **detail)
        raise HTTPException(status_code=status.HTTP_409_CONFLICT, detail=reason)
    allowed, retry_s = request.app.state.launch_limiter.try_take()
    if not allowed:
        audit(request, "launch", "refused: rate limit", **detail)
        raise HTTPException(status_code=status.HTTP_429_TOO_MANY_REQUESTS,
                            detail=f"launch rate limit reached; retry in {retry_s:.1f} s",
                            headers={"Retry-After": str(max(1, round(retry_s)))})  # fmt: skip
    return _answer(request, runtime, cmd.Launch(**body.model_dump()), "launch", detail)
