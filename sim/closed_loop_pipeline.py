"""The paper's pipeline as one evaluation step: EKF -> rollout/gate -> planner -> swing FSM -> u_plan -> SONIC bytes.

Used by sim.evaluation (and the `cyboracket eval` command). Everything it calls is the team's
pure pipeline code; it only sequences the stages for one control tick and encodes the
planner message exactly as the bridge would put it on the wire.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

from pipeline.estimation.ekf import BallFilter, EkfConfig
from pipeline.estimation.prediction import PredictionConfig, export_gate, rollout
from pipeline.kinematics.g1 import G1Kinematics
from pipeline.kinematics.reach import ReachConfig, build_reach_region
from pipeline.planning.base_motion import BasePose
from pipeline.planning.contacts import contact_candidates
from pipeline.planning.intercept import RACKET_CENTRE_IN_WRIST_M, InterceptPlanner, PlannerConfig
from pipeline.planning.swing import SwingConfig, SwingPhase, SwingStateMachine
from pipeline.planning.targets import TargetConfig, compute_task_command
from pipeline.sonic.mapping import MappingConfig, task_command_to_planner
from pipeline.sonic.protocol import encode_planner
from sim.evaluation import PipelineInput, PipelineOutput

log = logging.getLogger(__name__)

SONIC_WRIST_POINT_X_M = 0.18  # SONIC's wrist point: wrist_yaw_link + 0.18 m along the hand


@dataclass(frozen=True, kw_only=True)
class ClosedLoopPipelineConfig:
    """Configs of every stage, nested (defaults are each stage's own)."""

    ekf: EkfConfig = field(default_factory=EkfConfig)
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    reach: ReachConfig = field(
        default_factory=lambda: ReachConfig(num_samples=20_000, racket_offset_m=RACKET_CENTRE_IN_WRIST_M[0] - SONIC_WRIST_POINT_X_M)
    )


class CyboRacketPipeline:
    """Implements sim.evaluation.PipelineStep with the paper's chain."""

    def __init__(self, kinematics: G1Kinematics, config: ClosedLoopPipelineConfig | None = None) -> None:
        self.config = config or ClosedLoopPipelineConfig()
        self.kin = kinematics
        self.reach = build_reach_region(kinematics, self.config.reach)
        self.filter = BallFilter(self.config.ekf)
        self.planner = InterceptPlanner(self.reach, self.config.planner)
        self.swing = SwingStateMachine(self.config.swing)
        self._prev_nav = None
        self._t_prev: float | None = None
        self._phase = SwingPhase.READY
        self._clear_last()

    def _clear_last(self) -> None:
        # The last tick's intermediate results, for diagnostics and the operator console (read-only).
        self.last_estimate = None
        self.last_prediction = None
        self.last_gate = None
        self.last_plan = None
        self.last_status = None

    def reset(self) -> None:
        self.filter.reset()
        self.planner.reset()
        self.swing.reset()
        self._prev_nav = None
        self._t_prev = None
        self._phase = SwingPhase.READY
        self._clear_last()

    def step(self, inp: PipelineInput) -> PipelineOutput:
        cfg = self.config
        if inp.measurement is not None:
            t_meas, z_world, R_world = inp.measurement
            self.filter.step(t_meas, z_world, R_world)
        estimate = self.filter.predict_to(inp.t_s) if self.filter.initialised else None
        crossings: tuple = ()
        prediction = gate = None
        if estimate is not None:
            prediction = rollout(inp.t_s, estimate.x, cfg.ekf.model, cfg.prediction)
            # The hitting height is designated per ball from a band (pipeline.planning.contacts); the
            # paper's export gate (covariance, reaction window, workspace) runs on that candidate set.
            candidates = contact_candidates(prediction.times_s, prediction.p_world, prediction.v_world,
                                            prediction.bounce_times_s, cfg.planner.contact_heights_m)  # fmt: skip
            prediction = dataclasses.replace(prediction, crossings=candidates)
            gate = export_gate(prediction, estimate.P_pos, inp.t_s, inp.T_world_pelvis, cfg.prediction)
            if gate.ok:
                crossings = prediction.crossings
        pose = BasePose.from_transform(inp.T_world_pelvis)
        plan = self.planner.update(inp.t_s, crossings, pose, self._phase)
        status, _ = self.swing.step(inp.t_s, plan, pose)
        self._phase = status.phase
        self.last_estimate, self.last_prediction, self.last_gate, self.last_plan, self.last_status = (
            estimate, prediction, gate, plan, status)  # fmt: skip
        dt = None if self._t_prev is None else inp.t_s - self._t_prev
        self._t_prev = inp.t_s
        command = compute_task_command(plan, status, estimate, inp.T_world_pelvis, cfg.targets,
                                       previous_nav=self._prev_nav, dt_s=dt)  # fmt: skip
        self._prev_nav = command.nav
        message = task_command_to_planner(command, cfg.mapping)
        return PipelineOutput(planner_bytes=encode_planner(message), plan_valid=bool(plan.valid),
                              swing_active=bool(status.phase.is_swinging))  # fmt: skip

