"""FastAPI dependencies: the runtime, the parameter registry and the config held on app.state."""
from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Request

from cyboracket_console.api.config import ApiConfig


def get_runtime(request: Request) -> Any:
    return request.app.state.runtime


def get_registry(request: Request) -> Any:
    return request.app.state.registry


def get_config(request: Request) -> ApiConfig:
    return request.app.state.config


RuntimeDep = Annotated[Any, Depends(get_runtime)]
RegistryDep = Annotated[Any, Depends(get_registry)]
ConfigDep = Annotated[ApiConfig, Depends(get_config)]


def submit(runtime: Any, command: Any) -> Any:
    """Queue a command and return the runtime's ticket; its refusals become 422 (bad parameter) or 409 (not possible now)."""
    from fastapi import HTTPException

    from cyboracket_console.api.schemas import UNPROCESSABLE
    from cyboracket_console.params import ParamError

    try:
        return runtime.submit(command)
    except ParamError as exc:
        raise HTTPException(UNPROCESSABLE, str(exc)) from None
    except ValueError as exc:  # RuntimeCommandError: wrong backend, e-stop latched, ...
        raise HTTPException(409, str(exc)) from None
