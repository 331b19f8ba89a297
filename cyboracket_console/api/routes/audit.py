"""Operator audit trail: every control action (start, stop, e-stop, launch, parameter change, backend switch)
is logged at INFO on the ``cyboracket.audit`` logger with who (the client address) and when (UTC)."""
from __future__ import annotations

import logging
import time
from typing import Any

from fastapi import Request

AUDIT_LOGGER = "cyboracket.audit"
audit_log = logging.getLogger(AUDIT_LOGGER)


def client_address(request: Request) -> str:
    """host:port of the requesting client ("unknown" when the server does not know it)."""
    c = request.client
    return "unknown" if c is None else f"{c.host}:{c.port}"


def audit(request: Request, action: str, outcome: str = "accepted", **detail: Any) -> None:
    """One audit line: ``<UTC time> <client> <action> <outcome> key=value...``.

    action: what the operator asked for ("start", "estop", "launch", "set_params", ...);
    outcome: "accepted", "refused: <reason>" or "pending" (no verdict yet).
    """
    when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    extra = " ".join(f"{k}={v!r}" for k, v in detail.items())
    audit_log.info("%s client=%s action=%s outcome=%s%s", when, client_address(request), action, outcome,
                   f" {extra}" if extra else "")  # fmt: skip
