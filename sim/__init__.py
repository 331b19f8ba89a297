"""MuJoCo world for CyboRacket: G1 model resolution, scene, ball, executor, referee, evaluation."""
