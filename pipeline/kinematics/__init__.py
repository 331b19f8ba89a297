"""G1 kinematics through Pinocchio: forward kinematics, camera pose and arm reachability."""
