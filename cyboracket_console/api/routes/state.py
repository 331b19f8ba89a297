"""Read-only views: the latest snapshot, health and loop metrics."""
from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from cyboracket_console.api.deps import ConfigDep, RuntimeDep
from cyboracket_console.api.schemas import Health
from cyboracket_console.api.serialize import metrics_dict, snapshot_to_state
from cyboracket_console.runtime.snapshot import SessionState

router = APIRouter(prefix="/api", tags=["state"])
STALE_AFTER_S = 2.0


@router.get("/state")
def get_state(runtime: RuntimeDep) -> dict[str, Any]:
    """The latest snapshot. ``plan`` and ``fallback_plan`` are always objects (schema PlanSummary), never
    null: without a plan they read ``valid: false`` with the reason in ``reasons``."""
    return snapshot_to_state(runtime.snapshot())


@router.get("/health", response_model=Health)
def health(runtime: RuntimeDep, config: ConfigDep) -> Health:
    snap = runtime.snapshot()
    age = time.time() - snap.wall_time_s if snap.wall_time_s else None
    degraded = snap.state == SessionState.FAULT or (age is not None and age > STALE_AFTER_S and snap.state == SessionState.RUNNING)
    return Health(status="degraded" if degraded else "ok", state=snap.state.value, backend=snap.backend,
                  snapshot_age_s=age, seq=snap.seq, errors=list(snap.errors), auth_required=config.requires_token)  # fmt: skip


@router.get("/metrics")
def metrics(runtime: RuntimeDep) -> dict[str, Any]:
    return metrics_dict(runtime.metrics())
