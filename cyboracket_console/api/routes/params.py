"""Tunable parameters: GET the registry and current values, PUT validated changes (422 with the reason otherwise)."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request

from cyboracket_console.api.deps import RegistryDep, RuntimeDep, submit
from cyboracket_console.api.routes.audit import audit
from cyboracket_console.api.schemas import UNPROCESSABLE, Accepted, ParamsResponse, ParamsUpdate
from cyboracket_console.api.security import Authorized
from cyboracket_console.params import PARAM_SET_FORMAT, ParamError
from cyboracket_console.runtime import commands as cmd

router = APIRouter(prefix="/api/params", tags=["params"])


@router.get("", response_model=ParamsResponse)
def get_params(runtime: RuntimeDep, registry: RegistryDep) -> ParamsResponse:
    values = dict(registry.defaults())
    values.update(runtime.snapshot().params or {})
    return ParamsResponse(values=values, specs=[s.to_dict() for s in registry.specs])


@router.put("", response_model=Accepted)
def put_params(body: ParamsUpdate, request: Request, runtime: RuntimeDep, registry: RegistryDep, _: Authorized) -> Accepted:
    try:
        checked = _checked_values(body, runtime, registry)
        submit(runtime, cmd.SetParams(values=checked))
    except HTTPException as exc:
        audit(request, "set_params", f"refused: {exc.detail}", values=body.values)
        raise
    audit(request, "set_params", "accepted", values=checked)
    return Accepted(command="set_params", detail={"values": checked})


def _checked_values(body: ParamsUpdate, runtime, registry) -> dict:
    """The validated values of ``body`` (HTTPException 422 with the reason otherwise)."""
    if body.format is not None and body.format != PARAM_SET_FORMAT:
        raise HTTPException(UNPROCESSABLE, f"unsupported parameter-set format {body.format!r}; "
                            f"expected {PARAM_SET_FORMAT!r}")  # fmt: skip
    if not body.values:
        raise HTTPException(UNPROCESSABLE, "no parameter values given")
    try:
        checked = registry.validate_many(body.values, allow_text=False)
        current = dict(registry.defaults())
        current.update(runtime.snapshot().params or {})
        registry.check_pairs({**current, **checked})  # e.g. hue_min above the live hue_max
    except ParamError as exc:
        raise HTTPException(UNPROCESSABLE, str(exc)) from None
    return checked


@router.post("/reset", response_model=Accepted)
def reset_params(request: Request, runtime: RuntimeDep, _: Authorized) -> Accepted:
    try:
        submit(runtime, cmd.ResetParams())
    except HTTPException as exc:
        audit(request, "reset_params", f"refused: {exc.detail}")
        raise
    audit(request, "reset_params", "accepted")
    return Accepted(command="reset_params")
