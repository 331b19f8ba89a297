"""G1 kinematics figures: Pinocchio FK / Jacobian / IK timings and success, and the right-arm reach region."""
from __future__ import annotations

import platform
import time

import numpy as np

from pipeline.kinematics.g1 import G1_JOINT_NAMES, G1Kinematics, arm_joint_names
from pipeline.kinematics.reach import ReachConfig, build_reach_region, sample_contact_points
from sim.g1_model import resolve_g1_mjcf


def _per_call_us(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n * 1e6


def main(num_ik_targets: int = 200, seed: int = 0) -> None:
    source = resolve_g1_mjcf()
    kin = G1Kinematics.from_mjcf(source.path)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"model: {source.kind} ({source.path.name}), nq={kin.model.nq}, nv={kin.model.nv}")
    q = kin.ready_q()
    print(f"forward (all {len(kin.body_names)} bodies + 3 SONIC points): {_per_call_us(lambda: kin.forward(q), 2000):.1f} us")
    print(f"frame_pose(sonic_right_wrist): {_per_call_us(lambda: kin.frame_pose(q, 'sonic_right_wrist'), 5000):.1f} us")
    print(f"frame_jacobian(sonic_right_wrist): {_per_call_us(lambda: kin.frame_jacobian(q, 'sonic_right_wrist'), 5000):.1f} us")

    rng = np.random.default_rng(seed)
    arm = [G1_JOINT_NAMES.index(n) for n in arm_joint_names("right")]
    for label, spread in (("near ready (+/-0.5 rad)", 0.5), ("anywhere in limits", None)):
        ok, errors, start = 0, [], time.perf_counter()
        for _ in range(num_ik_targets):
            q_goal = q.copy()
            if spread is None:
                q_goal[arm] = rng.uniform(kin.q_lower[arm], kin.q_upper[arm])
            else:
                q_goal[arm] = np.clip(q[arm] + rng.uniform(-spread, spread, 7), kin.q_lower[arm], kin.q_upper[arm])
            result = kin.solve_arm_ik("right", kin.frame_pose(q_goal, "sonic_right_wrist"), q)
            ok += result.converged
            errors.append(result.position_error_m)
        ms = (time.perf_counter() - start) / num_ik_targets * 1e3
        p50, p95 = np.percentile(errors, [50, 95]) * 1e3
        print(f"IK 6-D right wrist, targets {label}: {ok}/{num_ik_targets} converged, "
              f"position error p50 {p50:.2f} mm p95 {p95:.1f} mm, {ms:.2f} ms per solve")  # fmt: skip

    for config in (ReachConfig(), ReachConfig(include_waist=False), ReachConfig(racket_offset_m=0.3)):
        start = time.perf_counter()
        region = build_reach_region(kin, config)
        seconds = time.perf_counter() - start
        _, fresh = sample_contact_points(kin, ReachConfig(num_samples=5000, seed=seed + 1, include_waist=config.include_waist,
                                                         racket_offset_m=config.racket_offset_m))  # fmt: skip
        s = region.summary
        print(f"reach waist={config.include_waist} racket={config.racket_offset_m:.2f} m: built in {seconds:.2f} s "
              f"({config.num_samples} samples, {config.voxel_size_m * 100:.0f} cm voxels, grid {region.shape}); "
              f"radius from shoulder {s.min_radius_m:.2f}-{s.max_radius_m:.2f} m, z {s.z_min_m:.2f}..{s.z_max_m:.2f} m, "
              f"x {s.x_min_m:.2f}..{s.x_max_m:.2f} m, y {s.y_min_m:.2f}..{s.y_max_m:.2f} m, volume {s.volume_m3:.2f} m^3, "
              f"right side {s.fraction_right:.0%}, fresh samples inside {region.contains(fresh).mean():.2%}")  # fmt: skip


if __name__ == "__main__":
    main()
