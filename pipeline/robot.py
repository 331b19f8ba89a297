"""The robot's fixed numbers, in one place: SONIC's VR points, pelvis heights, speed bands, the racket.

Every stage that needs one of these imports it from here (pure constants, numpy-free), so a
value cannot drift between the planner, the target generator, the reach region and the SONIC
mapping. The simulator (sim/) keeps its own copies on purpose: it models the robot and must not
share the pipeline's assumptions.

Sources: SONIC's VR 3-point offsets and locomotion speed bands from SONIC's deploy code
(docs SONIC_INTERFACE.md, REFERENCE_NUMBERS.md); the pelvis height from Unitree's G1 MJCF
(g1_29dof.xml, pelvis body at z = 0.793 m with straight legs); the racket centre from
sim.racket.RacketConfig's default geometry; the contact posture and template from forward
kinematics of Unitree's MJCF (both checked in tests/test_intercept.py).
"""
from __future__ import annotations

from types import MappingProxyType

# --- SONIC's VR 3-point targets: offset of each point in its parent body's frame [m] -------------------
SONIC_HEAD_OFFSET_M: tuple[float, float, float] = (0.0, 0.0, 0.35)  # in torso_link
SONIC_LEFT_WRIST_OFFSET_M: tuple[float, float, float] = (0.18, -0.025, 0.0)  # in left_wrist_yaw_link
SONIC_RIGHT_WRIST_OFFSET_M: tuple[float, float, float] = (0.18, 0.025, 0.0)  # in right_wrist_yaw_link

# --- Pelvis height [m]: Unitree's G1 standing with straight legs (MJCF pelvis body z) ------------------
NOMINAL_PELVIS_HEIGHT_M = 0.793

# --- SONIC's locomotion speed bands [m/s]: slow walk 0.1-0.8, walk 0.8-2.5, run 2.5-7.5 -----------------
SLOW_WALK_MIN_MPS = 0.1
SLOW_WALK_MAX_MPS = 0.8
WALK_MAX_MPS = 2.5
RUN_MAX_MPS = 7.5

# --- Racket ------------------------------------------------------------------------------------------
# Centre of the string bed in right_wrist_yaw_link [m]: sim.racket.RacketConfig's default
# grip_offset + handle_length + head_length / 2 (checked in tests/test_intercept.py).
RACKET_CENTRE_IN_WRIST_M: tuple[float, float, float] = (0.44, 0.0, 0.0)

# --- Contact posture ---------------------------------------------------------------------------------
# Right-arm contact posture [rad] (forehand, racket face towards +x, shaft pointing to the right).
CONTACT_ARM_POSTURE: MappingProxyType[str, float] = MappingProxyType(
    {
        "right_shoulder_pitch_joint": -0.83,
        "right_shoulder_roll_joint": -0.31,
        "right_shoulder_yaw_joint": -0.53,
        "right_elbow_joint": 0.67,
        "right_wrist_roll_joint": -0.02,
        "right_wrist_pitch_joint": 0.24,
        "right_wrist_yaw_joint": -1.17,
    }
)
# r_hit: racket centre in the pelvis frame at CONTACT_ARM_POSTURE (other joints at the ready
# stance), from G1Kinematics forward kinematics of Unitree's MJCF (checked in the tests).
CONTACT_TEMPLATE_M: tuple[float, float, float] = (0.3359, -0.6976, 0.1647)
