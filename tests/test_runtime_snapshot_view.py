"""The SnapshotBuilder reads a frozen RuntimeView, never the runtime: it builds snapshots without one, and no import reaches the runtime."""
import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cyboracket_console.runtime.backends import RobotSample
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionState
from cyboracket_console.runtime.snapshot_builder import RuntimeView, SnapshotBuilder

RUNTIME_DIR = Path(__file__).resolve().parents[1] / "cyboracket_console" / "runtime"


def _view(**changes) -> RuntimeView:
    T = np.eye(4)
    T[:3, 3] = (1.0, -0.5, 0.793)
    robot = RobotSample(t_s=2.0, q_joints=np.zeros(29), T_world_pelvis=T, T_world_camera=T)
    fields = dict(t_s=2.0, state=SessionState.RUNNING, backend_name="sim", realtime=True, robot=robot, estimate=None,
                  last_plan=None, fallback=None, last_command=None, swing_phase="APPROACH", hit_height_m=0.95,
                  metrics=LoopMetrics(rates_hz={"command": 100.0}), params={"hit_height": 0.95},
                  errors=("t=1.000s something",), recording_path=None)  # fmt: skip
    fields.update(changes)
    return RuntimeView(**fields)


def test_a_snapshot_is_built_from_a_view_alone():
    builder = SnapshotBuilder()
    snap = builder.build(_view())
    assert snap.seq == 1 and snap.t_s == 2.0 and snap.state == SessionState.RUNNING and snap.realtime
    np.testing.assert_allclose(snap.robot.T_world_pelvis[:3, 3], (1.0, -0.5, 0.793))
    assert not snap.robot.T_world_pelvis.flags.writeable  # readers get read-only copies
    assert snap.swing.phase == "APPROACH" and snap.plans.current is None and snap.prediction is None
    assert snap.errors == ("t=1.000s something",) and snap.params == {"hit_height": 0.95}
    assert builder.build(_view(t_s=float("-inf"), robot=None)).t_s == 0.0  # a clock that has not started reads 0
    assert builder.build(_view()).seq == 3


def test_the_view_is_frozen():
    view = _view()
    with pytest.raises(dataclasses.FrozenInstanceError):
        view.state = SessionState.FAULT


def test_the_builder_does_not_keep_the_robot_arrays_it_was_shown():
    T = np.eye(4)
    robot = RobotSample(t_s=0.0, q_joints=np.zeros(29), T_world_pelvis=T, T_world_camera=T)
    snap = SnapshotBuilder().build(_view(robot=robot))
    T[0, 3] = 9.0  # the runtime reuses its array
    assert snap.robot.T_world_pelvis[0, 3] == 0.0


def _static_imports(module: Path) -> set[str]:
    """Every module a file imports, TYPE_CHECKING blocks included (an import cycle for a type is still a cycle)."""
    names = set()
    for node in ast.walk(ast.parse(module.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_snapshot_builder_reaches_neither_the_runtime_nor_its_parts():
    seen, todo = set(), ["cyboracket_console.runtime.snapshot_builder"]
    while todo:
        name = todo.pop()
        path = RUNTIME_DIR / f"{name.rsplit('.', 1)[-1]}.py"
        if name in seen or not name.startswith("cyboracket_console.runtime.") or not path.exists():
            continue
        seen.add(name)
        todo.extend(_static_imports(path))
    parts = {f"cyboracket_console.runtime.{m}" for m in ("loops", "scheduler", "session", "steps")}
    assert not seen & parts, f"snapshot_builder imports {sorted(seen & parts)}"
