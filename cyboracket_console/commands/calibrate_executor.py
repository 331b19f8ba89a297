"""`cyboracket calibrate-executor LOG.mcap`: fit the sonic executor's base response and arm lag from a recording.

The recording needs the ``/sonic/planner`` channel (the commands our bridge sent) and ``/sonic/g1_debug``
(SONIC's state map: ``base_trans_target``, ``body_q``, ``body_q_target``); the G1's envelope is fitted
where it also has ``/robot/state`` (the pipeline's pelvis estimate: leg odometry over g1_debug, as the
runtime records it; SONIC publishes no measured position). The fitted parameter set is written as JSON
that ``--executor-params`` of eval, run, console and sim.executor_process load.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

G1_DEBUG_TOPIC = "/sonic/g1_debug"
PLANNER_TOPIC = "/sonic/planner"
ROBOT_STATE_TOPIC = "/robot/state"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate-executor",
        help="fit the sonic executor's base response and arm tracking lag from a recording (commands + g1_debug)",
        description=(
            "Replays the recorded planner commands through the SONIC base model and fits its lag, root spring and "
            "speed bands to g1_debug's base_trans_target; the G1's acceleration envelope and speed cap from the "
            "recorded pose estimate (/robot/state) where the recording has one; the arm tracking lag from body_q against body_q_target. Writes "
            "a parameter file for --executor-params."
        ),
    )
    p.add_argument("log", type=Path, metavar="LOG.mcap", help="session recording with /sonic/planner and /sonic/g1_debug")
    p.add_argument("--out", type=Path, default=Path("executor_params.json"), help="parameter file to write")
    p.add_argument("--max-iterations", type=int, default=300, help="Nelder-Mead iterations of the base fit")
    p.set_defaults(func=run)


def messages_from_recording(recording) -> list:
    """(t_s, PlannerMessage) of the recorded ``/sonic/planner`` channel."""
    import numpy as np

    from pipeline.sonic.protocol import PlannerMessage

    out = []
    for m in recording.messages(PLANNER_TOPIC):
        d = m.data
        out.append((m.t_s, PlannerMessage(mode=int(d["mode"]), movement=np.asarray(d["movement"], float),
                                          facing=np.asarray(d["facing"], float), speed=float(d.get("speed", -1.0)),
                                          height=float(d.get("height", -1.0)))))  # fmt: skip
    return out


def debug_from_recording(recording) -> list[dict]:
    return [{"t_s": m.t_s, **m.data} for m in recording.messages(G1_DEBUG_TOPIC)]


def measured_path_from_recording(recording):
    """(t_s (n,), p_xy (n, 2), yaw (n,)) of the recorded pelvis estimate (``/robot/state``), or None without one."""
    import numpy as np

    rows = []
    for m in recording.messages(ROBOT_STATE_TOPIC):
        T = np.asarray(m.data.get("T_world_pelvis") or [], dtype=float).reshape(-1)
        if T.size == 16 and np.all(np.isfinite(T)):
            T = T.reshape(4, 4)
            rows.append((m.t_s, T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])))
    if not rows:
        return None
    a = np.array(rows)
    return a[:, 0], a[:, 1:3], a[:, 3]


def record_g1_debug(recorder, t_s: float, state: dict) -> None:
    """Write the recorded g1_debug fields of a state map to a SessionRecorder (as the runtime does)."""
    from cyboracket_console.runtime.recording import g1_debug_payload

    recorder.write(G1_DEBUG_TOPIC, t_s, g1_debug_payload(state))


def record_pose_estimate(recorder, t_s: float, T_world_pelvis) -> None:
    """Write a pelvis pose estimate (4, 4) as the runtime's ``/robot/state`` carries it."""
    import numpy as np

    recorder.write(ROBOT_STATE_TOPIC, t_s, {"T_world_pelvis": np.asarray(T_world_pelvis, dtype=float)})


def record_planner(recorder, t_s: float, msg) -> None:
    """Write a planner message as the runtime records it (cyboracket_console.runtime.loops)."""
    recorder.write(PLANNER_TOPIC, t_s, {"mode": msg.mode, "movement": msg.movement, "facing": msg.facing,
                                        "speed": msg.speed, "height": msg.height})  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from cyboracket_console.runtime.recording import RecordingError, load_session
    from sim.executor_calibration import CalibrationError, calibrate
    from sim.executor_params import save_params

    try:
        recording = load_session(args.log)
        result = calibrate(messages_from_recording(recording), debug_from_recording(recording),
                           max_iterations=args.max_iterations, measured_path=measured_path_from_recording(recording))  # fmt: skip
    except (RecordingError, CalibrationError, KeyError) as exc:
        print(f"error: cannot calibrate from {args.log}: {exc}", file=sys.stderr)
        return 2
    save_params(args.out, result.base, arm_tracking_lag_s=result.arm_tracking_lag_s,
                velocity_rms_mps=result.velocity_rms_mps, identified=list(result.identified), source=str(args.log))  # fmt: skip
    b = result.base
    print(f"root spring halflife {b.position_halflife_s:.3f} s, pick-up delay {0.5 * b.pickup_jitter_s * 1e3:.0f} ms "
          f"(+ {b.look_ahead_frames} x {b.control_period_s * 1e3:.0f} ms look-ahead)", file=sys.stderr)  # fmt: skip
    print(f"bands: slow walk {b.slow_walk_band_mps}, walk {b.walk_band_mps}, run {b.run_band_mps} m/s", file=sys.stderr)
    print(f"envelope: {b.max_speed_mps:.2f} m/s, forward {b.max_accel_forward_mps2:.2f}, backward "
          f"{b.max_accel_backward_mps2:.2f}, sideways {b.max_accel_lateral_mps2:.2f} m/s^2", file=sys.stderr)  # fmt: skip
    lag = result.arm_tracking_lag_s
    print(f"arm tracking lag {'n/a' if lag is None else f'{lag * 1e3:.0f} ms'}; reference velocity residual "
          f"{result.velocity_rms_mps:.3f} m/s RMS; identified: {', '.join(result.identified)}", file=sys.stderr)  # fmt: skip
    print(f"wrote {args.out}", file=sys.stderr)
    print(json.dumps({"out": str(args.out), "identified": list(result.identified)}))
    return 0
