"""Recorded sessions (*.mcap in the sessions folder): list and download."""
from __future__ import annotations

import re

from fastapi import APIRouter, HTTPException, status
from fastapi.responses import FileResponse

from cyboracket_console.api.deps import ConfigDep
from cyboracket_console.api.schemas import UNPROCESSABLE, SessionInfo
from cyboracket_console.api.security import Authorized

router = APIRouter(prefix="/api/sessions", tags=["sessions"])
SESSION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,200}\.mcap$")


@router.get("", response_model=list[SessionInfo])
def list_sessions(config: ConfigDep, _: Authorized) -> list[SessionInfo]:
    folder = config.sessions_dir
    if not folder.is_dir():
        return []
    files = sorted(folder.glob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)
    return [SessionInfo(name=p.name, size_bytes=p.stat().st_size, modified_unix_s=p.stat().st_mtime) for p in files]


@router.get("/{name}")
def download_session(name: str, config: ConfigDep, _: Authorized) -> FileResponse:
    if not SESSION_NAME.match(name):
        raise HTTPException(UNPROCESSABLE, "a session name is a file name ending in .mcap "
                            "(letters, digits, '_', '-', '.')")  # fmt: skip
    folder = config.sessions_dir.resolve()
    path = (folder / name).resolve()
    if path.parent != folder or not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no session {name!r} in {folder}")
    return FileResponse(path, media_type="application/octet-stream", filename=name)
