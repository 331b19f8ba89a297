"""The pure core imports none of the IO or GUI stacks (CONVENTIONS habit 1)."""
import subprocess
import sys

CORE_MODULES = [
    "pipeline.frames",
    "pipeline.robot",
    "pipeline.court",
    "pipeline.perception.geometry",
    "pipeline.estimation.dynamics",
    "pipeline.estimation.ekf",
    "pipeline.estimation.prediction",
    # all of planning, the target generator's SE(3) interpolation included (numpy, no pinocchio)
    "pipeline.planning.plan",
    "pipeline.planning.command",
    "pipeline.planning.base_motion",
    "pipeline.planning.impact",
    "pipeline.planning.intercept",
    "pipeline.planning.swing",
    "pipeline.planning.easing",
    "pipeline.planning.stroke",
    "pipeline.planning.head",
    "pipeline.planning.navigation",
    "pipeline.planning.targets_config",
    "pipeline.planning.targets",
    # the one configuration tree and the core that runs the stages (their heavy parts load on first use)
    "pipeline.config",
    "pipeline.core",
]
FORBIDDEN = ["viser", "fastapi", "mujoco", "zmq", "uvicorn", "torch", "cv2", "pinocchio"]


def test_core_imports_no_io_stacks():
    code = (
        "import importlib, sys\n"
        f"for m in {CORE_MODULES!r}: importlib.import_module(m)\n"
        f"bad = [f for f in {FORBIDDEN!r} if f in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"core pulled in: {out}"


def test_config_and_core_import_no_io_or_model_stacks():
    """The whole config tree and the core import without pyzmq, torch, OpenCV or a GUI: the detector,
    the colour mask and the SONIC sockets import those on use (a robot integrator can build and tune
    the pipeline's config on a machine without them)."""
    forbidden = ["viser", "fastapi", "mujoco", "zmq", "uvicorn", "torch", "cv2"]
    code = (
        "import sys\n"
        "import pipeline.config, pipeline.core\n"
        "pipeline.config.PipelineConfig()\n"
        f"bad = [f for f in {forbidden!r} if f in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"config/core pulled in: {out}"
