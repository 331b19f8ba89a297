"""Closed-loop diagnostics: why trials miss, trial by trial.

Runs N ball-machine trials through the same loop as benchmarks/closed_loop.py and records,
per trial: the planner's and the export gate's most frequent reasons while no plan was valid,
the true ball's post-bounce apex, the committed swing's planned contact time against the
first racket contact, the base position error and speed at the planned contact, the racket
string-bed centre's distance to the ball at the planned contact (and the smallest distance
over the trial with its time offset), the racket speed achieved against the planned one,
and where a return landed. Prints a table and aggregates; ``--out FILE`` writes JSONL.

    python benchmarks/closed_loop_diagnostics.py --trials 30
"""
from __future__ import annotations

import argparse
import ast
import json
import logging
import re
import time
from collections import Counter

import numpy as np

from sim.ball_machine import BallMachine
from benchmarks.closed_loop import planner_model
from pipeline.config import pipeline_config_for_executor, replace_paths
from pipeline.core import PipelineCore
from sim.evaluation import EvalConfig, PerceptionConfig, run_trial, summarize, trial_rng
from sim.executor import WholeBodyExecutor
from sim.executor_params import DEFAULT_EXECUTOR, EXECUTOR_KINDS, make_executor
from pipeline.robot import SONIC_RIGHT_WRIST_OFFSET_M
from sim.racket import STRINGS_GEOM
from sim.world import SimWorld

_NUM = re.compile(r"-?\d+\.?\d*")


def _generic(reason: str) -> str:
    """A reason string with its numbers replaced, so that reasons can be counted."""
    return _NUM.sub("#", reason)


class TrialProbe:
    """Observer for sim.evaluation.run_trial that keeps the per-tick figures diagnostics need."""

    def __init__(self, world: SimWorld) -> None:
        import mujoco

        self._strings = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_GEOM, STRINGS_GEOM)
        self._wrist = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "right_wrist_yaw_link")
        self.ticks: list[dict] = []
        self.planner_reasons: Counter = Counter()
        self.gate_reasons: Counter = Counter()

    def __call__(self, world, pipeline, inp, out, contacts) -> None:
        p_ball, v_ball = world.ball_state()
        cycle, cmd = pipeline.last_plan, pipeline.last_command
        plan = cycle.plan if cycle is not None else None
        gate = cycle.export if cycle is not None else None
        status = cmd.status if cmd is not None else None
        if gate is not None and not gate.ok:
            for r in gate.reasons:
                self.gate_reasons[_generic(r)] += 1
        if plan is not None and not plan.valid and gate is not None and gate.ok:
            for r in plan.reasons:
                self.planner_reasons[_generic(r.split(": ", 1)[-1])] += 1
        committed = status.committed_plan if status is not None else None
        T_wp = world.base_pose()
        T_ww = world.body_pose(self._wrist)
        p_vr = T_ww[:3, :3] @ np.asarray(SONIC_RIGHT_WRIST_OFFSET_M) + T_ww[:3, 3]
        p_vr_cmd = None
        if cmd is not None:
            T_cmd = cmd.command.T_pelvis_right_wrist
            p_vr_cmd = T_wp[:3, :3] @ T_cmd[:3, 3] + T_wp[:3, 3]
        self.ticks.append({"p_vr": p_vr, "p_vr_cmd": p_vr_cmd,
            "t": world.t_s, "p_ball": p_ball, "v_ball": v_ball,
            "p_racket": world.data.geom_xpos[self._strings].copy(),
            "n_racket": world.data.geom_xmat[self._strings].reshape(3, 3)[:, 1].copy(),
            "racket_contact": any(c.geom in world.info.racket_geoms for c in contacts),
            "p_base": world.base_pose()[:3, 3].copy(),
            "phase": None if status is None else status.phase.name,
            "timeline": None if status is None else status.timeline,
            "committed": committed, "valid": bool(plan is not None and plan.valid),
            "floor": any(c.geom == world.floor_geom for c in contacts),
        })  # fmt: skip


def _central_velocity(p: np.ndarray, t: np.ndarray, i: int) -> np.ndarray:
    """Central-difference velocity of the samples p (N, ...) at times t (N,) at index 0 < i < N - 1."""
    return (p[i + 1] - p[i - 1]) / (t[i + 1] - t[i - 1])


def analyse(probe: TrialProbe, result) -> dict:
    """Per-trial figures from a probe and the trial's result."""
    ticks = probe.ticks
    t = np.array([k["t"] for k in ticks])
    p_ball = np.array([k["p_ball"] for k in ticks])
    p_racket = np.array([k["p_racket"] for k in ticks])
    row: dict = {"index": result.index, "speed": round(result.launch.speed_mps, 1),
                 "lateral": round(result.lateral_offset_m, 2), "reason": result.verdict.reason or "return",
                 "hit": result.verdict.hit}  # fmt: skip
    floor_idx = [i for i, k in enumerate(ticks) if k["floor"]]
    if floor_idx:
        i0 = floor_idx[0]
        hit_t = result.verdict.t_hit_s if result.verdict.t_hit_s is not None else np.inf
        after = [i for i in range(i0, len(ticks)) if t[i] < hit_t]
        row["apex_after_bounce_m"] = round(float(p_ball[after, 2].max()), 3) if after else None
    row["top_planner_reason"] = probe.planner_reasons.most_common(1)[0][0] if probe.planner_reasons else None
    row["top_gate_reason"] = probe.gate_reasons.most_common(1)[0][0] if probe.gate_reasons else None
    plans = [k["committed"] for k in ticks if k["committed"] is not None]
    tls = [k["timeline"] for k in ticks if k["timeline"] is not None]
    row["swung"] = bool(plans)
    if plans and tls:
        plan, tl = plans[-1], tls[-1]
        t_c = tl.t_contact_s
        i = int(np.argmin(np.abs(t - t_c)))
        row["t_contact_planned"] = round(t_c, 3)
        row["t_first_valid"] = round(float(t[[k["valid"] for k in ticks].index(True)]), 3) if any(k["valid"] for k in ticks) else None
        row["t_swing_start"] = round(tl.t_start_s, 3)
        row["backswing_s"] = round(tl.t_cock_s - tl.t_start_s, 3)
        row["base_err_m"] = round(float(np.linalg.norm(ticks[i]["p_base"][:2] - plan.p_world_base_des[:2])), 3)
        if 0 < i < len(ticks) - 1:
            v_base = _central_velocity(np.array([k["p_base"][:2] for k in ticks[i - 1:i + 2]]), t[i - 1:i + 2], 1)
            row["base_speed_mps"] = round(float(np.linalg.norm(v_base)), 2)
        row["racket_ball_err_m"] = round(float(np.linalg.norm(p_racket[i] - p_ball[i])), 3)
        # The arm's tracking: the VR wrist point against the commanded one (world, through the pelvis of the
        # command's tick), at the planned contact, for the best of 0-150 ms of lag.
        errs = []
        for lag in range(0, 10):
            j0 = i - lag
            if j0 >= 0 and ticks[j0]["p_vr_cmd"] is not None:
                errs.append((float(np.linalg.norm(ticks[i]["p_vr"] - ticks[j0]["p_vr_cmd"])), lag))
        if errs:
            row["wrist_track_err_m"] = round(errs[0][0], 3)
            best = min(errs)
            row["wrist_track_err_best_m"], row["wrist_track_lag_ticks"] = round(best[0], 3), best[1]
        row["racket_vs_plan_hit_m"] = np.round(p_racket[i] - plan.p_world_hit, 3).tolist()
        row["ball_vs_plan_hit_m"] = np.round(p_ball[i] - plan.p_world_hit, 3).tolist()
        d = np.linalg.norm(p_racket - p_ball, axis=1)
        j = int(np.argmin(d))
        row["min_racket_ball_m"] = round(float(d[j]), 3)
        row["t_min_minus_contact_s"] = round(float(t[j] - t_c), 3)
        if 0 < i < len(ticks) - 1:
            v_r = _central_velocity(p_racket, t, i)
            row["racket_speed_mps"] = round(float(np.linalg.norm(v_r)), 2)
            row["racket_speed_along_n_mps"] = round(float(v_r @ plan.d_swing_world), 2)
        row["racket_speed_planned_mps"] = round(float(plan.racket_speed_mps), 2)
        # Fastest racket motion during the backswing: a normal one turns the racket back at 3-6 m/s; an arm
        # that jumps between IK branches moves it at 10+ m/s.
        cock = [j for j, k in enumerate(ticks) if k["phase"] == "COCK" and 0 < j < len(ticks) - 1]
        if cock:
            v_cock = [np.linalg.norm(_central_velocity(p_racket, t, j)) for j in cock]
            row["backswing_max_racket_mps"] = round(float(max(v_cock)), 2)
        n_act = ticks[i]["n_racket"]
        row["face_error_deg"] = round(float(np.degrees(np.arccos(min(abs(float(n_act @ plan.n_world_racket)), 1.0)))), 1)
        row["p_hit_planned"] = np.round(plan.p_world_hit, 2).tolist()
    if result.verdict.t_hit_s is not None:
        row["t_contact_actual"] = round(result.verdict.t_hit_s, 3)
        if "t_contact_planned" in row:
            row["contact_late_s"] = round(result.verdict.t_hit_s - row["t_contact_planned"], 3)
    hits = [i for i, k in enumerate(ticks) if k["racket_contact"]]
    if hits and hits[0] >= 2 and hits[0] + 3 < len(ticks):
        # Apparent restitution e_A and tangential retention k_t of the simulated impact, measured in the
        # frame of the string-bed centre's velocity: (v_out - V_r).n = -e_A (v_in - V_r).n.
        i = hits[0]
        v_in, v_out = ticks[i - 1]["v_ball"], ticks[i + 2]["v_ball"]
        v_r = (p_racket[i] - p_racket[i - 2]) / (t[i] - t[i - 2])
        n = ticks[i - 1]["n_racket"]
        rel_in, rel_out = v_in - v_r, v_out - v_r
        if rel_in @ n > 0:
            n = -n
        row["impact_e_apparent"] = round(float(-(rel_out @ n) / (rel_in @ n)), 3)
        t_in, t_out = rel_in - (rel_in @ n) * n, rel_out - (rel_out @ n) * n
        if np.linalg.norm(t_in) > 0.5:
            row["impact_k_t"] = round(float((t_out @ t_in) / (t_in @ t_in)), 3)
        row["impact_v_in_mps"] = round(float(np.linalg.norm(v_in)), 2)
        row["impact_v_out_mps"] = round(float(np.linalg.norm(v_out)), 2)
        row["impact_racket_mps"] = round(float(np.linalg.norm(v_r)), 2)
        row["impact_v_out"] = np.round(v_out, 2).tolist()
    row["landing"] = None if result.verdict.p_landing_world is None else [round(x, 2) for x in result.verdict.p_landing_world]
    return row


def _stats(rows: list[dict], key: str) -> str:
    vals = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
    if len(vals) == 0:
        return f"{key}: -"
    return f"{key}: n={len(vals)} median {np.median(vals):.3f} p10 {np.percentile(vals, 10):.3f} p90 {np.percentile(vals, 90):.3f}"


def main(*, trials: int = 30, seed: int = 0, preset: str = "standard", perception: str = "noisy", out: str | None = None,
         verbose: bool = False, pipeline_config=None, executor_config=None, world: SimWorld | None = None,
         perception_config: PerceptionConfig | None = None, executor: str = DEFAULT_EXECUTOR,
         executor_params: str | None = None, plan_for: str = "auto", overrides: dict | None = None) -> list[dict]:  # fmt: skip
    world = world or SimWorld()
    if executor_config is not None:
        executor = WholeBodyExecutor(world, executor_config)
    else:
        executor = make_executor(executor, world, executor_params)
    if pipeline_config is None:
        pipeline_config = pipeline_config_for_executor(planner_model(getattr(executor, "kind", "ideal"), executor_params, plan_for))
    if overrides:
        pipeline_config = replace_paths(pipeline_config, overrides)
    pipeline = PipelineCore.for_kinematics(executor.kin, pipeline_config)
    perception_config = perception_config or PerceptionConfig(mode=perception)
    config = EvalConfig(trials=trials, seed=seed, preset=preset, perception=perception_config,
                        executor=getattr(executor, "kind", "ideal"))
    machine = BallMachine(config.preset, config.seed, model=world.config.ball.model, court=world.config.court)
    rows, results = [], []
    wall0 = time.perf_counter()
    for i in range(trials):
        probe = TrialProbe(world)
        res = run_trial(world, executor, pipeline, machine.sample(), config, trial_rng(config.seed, i), index=i, observer=probe)
        results.append(res)
        row = analyse(probe, res)
        rows.append(row)
        if verbose:
            print(json.dumps(row))
    summary = summarize(results, time.perf_counter() - wall0)
    print(f"{trials} trials {preset}/{perception} seed {seed}: hit {summary['hit_rate']:.1%} return {summary['return_rate']:.1%} "
          f"misses {summary['miss_reasons']} RTF {summary['real_time_factor']:.2f}x")  # fmt: skip
    for reason in sorted({r["reason"] for r in rows}):
        sel = [r for r in rows if r["reason"] == reason]
        print(f"\n== {reason}: {len(sel)}")
        print("  planner reasons:", Counter(r["top_planner_reason"] for r in sel).most_common(4))
        print("  gate reasons:   ", Counter(r["top_gate_reason"] for r in sel).most_common(3))
        for key in ("apex_after_bounce_m", "base_err_m", "wrist_track_err_m", "wrist_track_err_best_m", "wrist_track_lag_ticks", "base_speed_mps", "racket_ball_err_m", "min_racket_ball_m", "t_min_minus_contact_s",
                    "contact_late_s", "impact_e_apparent", "impact_k_t", "impact_v_out_mps", "racket_speed_mps", "racket_speed_along_n_mps", "racket_speed_planned_mps", "face_error_deg", "backswing_s", "backswing_max_racket_mps"):  # fmt: skip
            print("  " + _stats(sel, key))
    if out:
        with open(out, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return rows


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="standard")
    parser.add_argument("--perception", default="noisy", choices=("truth", "noisy"))
    parser.add_argument("--out", default=None, help="JSONL of the per-trial rows")
    parser.add_argument("--executor", default=DEFAULT_EXECUTOR, choices=EXECUTOR_KINDS)
    parser.add_argument("--executor-params", default=None, help="sonic executor parameter file (calibrate-executor)")
    parser.add_argument("--plan-for", default="auto", help="the planner's executor model: auto, sonic, ideal or a .json")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="override a pipeline config value (a Python literal), e.g. planner.reaction_window_s[1]=2.0")
    parser.add_argument("--verbose", action="store_true", help="print every row")
    parser.add_argument("--max-range", type=float, default=None, help="perception range limit [m] (PerceptionConfig default)")
    a = parser.parse_args()
    pc = PerceptionConfig(mode=a.perception) if a.max_range is None else PerceptionConfig(mode=a.perception, max_range_m=a.max_range)
    main(trials=a.trials, seed=a.seed, preset=a.preset, perception=a.perception, out=a.out, verbose=a.verbose, perception_config=pc,
         executor=a.executor, executor_params=a.executor_params, plan_for=a.plan_for,
         overrides={k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in a.set)})
