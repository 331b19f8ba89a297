"""Recorded sessions (*.mcap in the sessions folder): list and download."""
from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from fastapi import APIRouter, HTTPException, status
from fastapi.responses import FileResponse

from cyboracket_console.api.deps import ConfigDep
from cyboracket_console.api.schemas import UNPROCESSABLE, SessionInfo
from cyboracket_console.api.security import Authorized

router = APIRouter(prefix="/api/sessions", tags=["sessions"])
SESSION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,200}\.mcap$")


def _session_file(folder: Path, path: Path) -> os.stat_result | None:
    """stat of a session served from `folder` (resolved): a regular file directly in it; None otherwise.

    A dangling symlink, a link out of the folder, a folder named *.mcap or a file removed meanwhile
    is no session (the download route refuses the same ones).
    """
    try:
        resolved = path.resolve()
        if resolved.parent != folder:
            return None
        st = resolved.stat()
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop on older Pythons
        return None
    return st if stat.S_ISREG(st.st_mode) else None


@router.get("", response_model=list[SessionInfo])
def list_sessions(config: ConfigDep, _: Authorized) -> list[SessionInfo]:
    folder = config.sessions_dir.resolve()
    if not folder.is_dir():
        return []
    found = [(p.name, st) for p in folder.glob("*.mcap") if (st := _session_file(folder, p)) is not None]
    found.sort(key=lambda item: item[1].st_mtime, reverse=True)
    return [SessionInfo(name=name, size_bytes=st.st_size, modified_unix_s=st.st_mtime) for name, st in found]


@router.get("/{name}")
def download_session(name: str, config: ConfigDep, _: Authorized) -> FileResponse:
    if not SESSION_NAME.match(name):
        raise HTTPException(UNPROCESSABLE, "a session name is a file name ending in .mcap "
                            "(letters, digits, '_', '-', '.')")  # fmt: skip
    folder = config.sessions_dir.resolve()
    if _session_file(folder, folder / name) is None:  # the message names no server path
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no session {name!r} in the sessions folder")
    return FileResponse((folder / name).resolve(), media_type="application/octet-stream", filename=name)
