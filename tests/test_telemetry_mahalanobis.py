"""The dashboard's Mahalanobis plot gets what its title says: each measurement's d^2 once, with whether it passed
the gate, and no value held while no measurement arrives."""
from __future__ import annotations

import numpy as np

from cyboracket_console.api.serialize import snapshot_to_telemetry
from cyboracket_console.runtime.snapshot import LoopMetrics, SessionState
from cyboracket_console.runtime.snapshot_builder import RuntimeView, SnapshotBuilder
from pipeline.estimation.ekf import BallFilter, EkfConfig, chi2_gate_threshold

G = 9.81


def _telemetry(builder: SnapshotBuilder, t_s: float, estimate, confidence: float) -> dict:
    view = RuntimeView(t_s=t_s, state=SessionState.RUNNING, backend_name="sim", realtime=False, robot=None,
                       estimate=estimate, last_plan=None, fallback=None, last_command=None, swing_phase="READY",
                       hit_height_m=0.95, metrics=LoopMetrics(), params={"gate_confidence": confidence}, errors=(),
                       recording_path=None)  # fmt: skip
    return snapshot_to_telemetry(builder.build(view))


def test_gated_measurements_are_marked_and_each_measurement_is_sent_with_its_time():
    """A dragged ball (the estimator's drag coefficients, integrated finely) measured at 60 Hz with 5 mm noise,
    and one reading 1.5 m off: that reading's d^2 is far above the gate (1.5 m against a few cm of sigma) and
    it alone is flagged gated."""
    from pipeline.estimation.dynamics import BallModel

    model = BallModel()
    rng = np.random.default_rng(4)
    confidence = 0.997
    ekf = BallFilter(EkfConfig(gate_confidence=confidence))
    builder = SnapshotBuilder()
    R = np.eye(3) * 0.005**2
    p, v = np.array([8.0, 0.2, 1.2]), np.array([-12.0, 0.0, 3.0])
    t_outlier = None
    for k in range(24):
        t = k / 60.0
        if k:
            for _ in range(100):  # 1/6000 s steps of the drag ODE
                a = np.array([0.0, 0.0, -G]) - (model.k1_per_s + model.k2_per_m * np.linalg.norm(v)) * v
                p, v = p + v / 6000.0 + 0.5 * a / 6000.0**2, v + a / 6000.0
        z = p + rng.normal(0.0, 0.005, 3)
        if k == 15:
            z, t_outlier = z + np.array([0.0, 1.5, 0.0]), t
        step = ekf.step(t, z, R)
        builder.note_measurement(z, step, t)
    frame = _telemetry(builder, 23 / 60.0, ekf.estimate(), confidence)
    gate = chi2_gate_threshold(confidence, 3)
    assert frame["gate_d2"] == round(gate, 3)
    recent = frame["d2_recent"]
    times = [r[0] for r in recent]
    assert times == sorted(times) and len(set(times)) == len(times)  # each measurement once, in time order
    assert recent[-1][0] == round(23 / 60.0, 4) and frame["d2"] == recent[-1][1]
    gated = [r for r in recent if not r[2]]
    assert [r[0] for r in gated] == [round(t_outlier, 4)] and gated[0][1] > 10.0 * gate
    assert all(r[1] < gate for r in recent if r[2])


def test_no_measurement_no_mahalanobis_point():
    builder = SnapshotBuilder()
    frame = _telemetry(builder, 1.0, None, 0.997)
    assert frame["d2"] is None and frame["d2_recent"] == []
