"""Record the executors' reference trajectories for tests/test_gait_equivalence.py.

A fixed command sequence (stand, walk, walk sideways while turning, run, stop, arm sweeps, a violent swing) is sent
at 100 Hz through each executor (``sonic``, ``ideal``) on a fresh SimWorld; every 10 ms the pelvis pose (free-joint
qpos: position, quaternion wxyz), the 29 joint positions and, for the sonic executor, the fall latch, the fall
monitor's signed ZMP distance, the gait's stance and step count are stored. The speed work on the executor must
reproduce these trajectories: the reference is recorded from the code before that work (the commit is stored in the
file as ``commit``).

    cd <repo> && PYTHONPATH=$PWD MUJOCO_GL=egl CYBORACKET_G1_MJCF=... python tests/data/make_gait_equivalence_reference.py
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np

REFERENCE_PATH = Path(__file__).with_name("gait_equivalence_reference.npz")
DURATION_S = 8.0
COMMAND_PERIOD_STEPS = 10  # 100 Hz commands at MuJoCo's 1 kHz
SAMPLE_PERIOD_STEPS = 10  # every 10 ms
STANCE_CODES = {"double": 0, "left": 1, "right": 2}


def command(t: float):
    """The planner message at time t [s]: (mode, movement, facing, speed, right wrist target or None)."""
    from pipeline.sonic.protocol import PlannerMessage

    def facing(deg: float) -> np.ndarray:
        return np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg)), 0.0])

    if t < 0.5:  # stand, no VR targets
        mode, move, face, speed, wrist = 0, np.zeros(3), facing(0.0), 0.0, None
    elif t < 2.5:  # walk forward, slow arm sweep
        wrist = [0.3 + 0.12 * math.sin(2 * math.pi * 1.0 * t), -0.25, 0.1 + 0.05 * math.cos(2 * math.pi * t)]
        mode, move, face, speed = 2, np.array([1.0, 0.0, 0.0]), facing(0.0), 1.0
    elif t < 4.0:  # walk diagonally left while turning to 60 deg
        wrist = [0.3, -0.25, 0.1]
        mode, move, face, speed = 2, np.array([0.5, 0.8, 0.0]), facing(60.0), 1.2
    elif t < 5.0:  # run forward-right
        wrist = [0.3, -0.3, 0.05]
        mode, move, face, speed = 3, np.array([1.0, -0.4, 0.0]), facing(30.0), 2.0
    elif t < 6.8:  # stop, forehand-like sweeps
        wrist = [0.3 + 0.25 * math.sin(2 * math.pi * 1.0 * t), -0.3, 0.1 + 0.1 * math.cos(2 * math.pi * t)]
        mode, move, face, speed = 0, np.zeros(3), facing(30.0), 0.0
    else:  # a violent swing: the wrist target jumps across the body at 4 Hz
        wrist = [0.35, -0.45 if math.sin(2 * math.pi * 4.0 * t) > 0 else 0.25, 0.3]
        mode, move, face, speed = 0, np.zeros(3), facing(30.0), 0.0
    if wrist is None:
        return PlannerMessage(mode=mode, movement=move, facing=face, speed=speed)
    return PlannerMessage(mode=mode, movement=move, facing=face, speed=speed,
                          vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                          vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip


def run(kind: str, duration_s: float = DURATION_S) -> dict[str, np.ndarray]:
    """The sequence through a fresh executor of ``kind``; arrays sampled every 10 ms (after each 10 ms of physics)."""
    from pipeline.sonic.protocol import encode_planner
    from sim.executor_params import make_executor
    from sim.world import SimWorld

    world = SimWorld()
    ex = make_executor(kind, world)
    ex.reset()
    qadr = world.model.joint("floating_base_joint").qposadr[0]
    rows: dict[str, list] = {"t_s": [], "base_qpos": [], "joint_q": [], "fell": [], "zmp_distance_m": [], "stance": [],
                             "step_count": []}  # fmt: skip
    n_steps = int(round(duration_s / world.timestep_s))
    for k in range(n_steps):
        if k % COMMAND_PERIOD_STEPS == 0:
            ex.receive(encode_planner(command(world.t_s)), world.t_s)
        world.step(1, pre_step=ex.pre_step)
        if (k + 1) % SAMPLE_PERIOD_STEPS == 0:
            rows["t_s"].append(world.t_s)
            rows["base_qpos"].append(world.data.qpos[qadr : qadr + 7].copy())
            rows["joint_q"].append(world.joint_q())
            if kind == "sonic":
                fs, st = ex.feasibility_state, ex.gait_state
                rows["fell"].append(bool(ex.fell))
                rows["zmp_distance_m"].append(math.nan if fs is None else fs.zmp_distance_m)
                rows["stance"].append(STANCE_CODES[st.stance])
                rows["step_count"].append(st.step_count)
    return {k: np.array(v) for k, v in rows.items() if v}


def main() -> None:
    repo = Path(__file__).resolve().parents[2]
    commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "sim"], capture_output=True, text=True).stdout
    if dirty.strip():
        print(f"warning: sim/ has uncommitted changes; the reference is not from commit {commit}", file=sys.stderr)
    out = {"commit": np.array(commit), "duration_s": np.array(DURATION_S)}
    for kind in ("sonic", "ideal"):
        for key, value in run(kind).items():
            out[f"{kind}_{key}"] = value
    np.savez_compressed(REFERENCE_PATH, **out)
    s_fell = out["sonic_fell"]
    print(f"wrote {REFERENCE_PATH} from commit {commit}: {len(out['sonic_t_s'])} samples per executor; sonic steps "
          f"{int(out['sonic_step_count'][-1])}, fell {bool(s_fell.any())}"
          + (f" at {out['sonic_t_s'][np.argmax(s_fell)]:.2f} s" if s_fell.any() else ""))  # fmt: skip


if __name__ == "__main__":
    main()
