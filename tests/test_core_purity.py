"""The pure core imports none of the IO or GUI stacks (CONVENTIONS habit 1)."""
import subprocess
import sys

CORE_MODULES = [
    "pipeline.frames",
    "pipeline.court",
    "pipeline.perception.geometry",
    "pipeline.estimation.dynamics",
    "pipeline.estimation.ekf",
    "pipeline.estimation.prediction",
    "pipeline.planning.command",
]
FORBIDDEN = ["viser", "fastapi", "mujoco", "zmq", "uvicorn", "torch", "cv2"]


def test_core_imports_no_io_stacks():
    code = (
        "import importlib, sys\n"
        f"for m in {CORE_MODULES!r}: importlib.import_module(m)\n"
        f"bad = [f for f in {FORBIDDEN!r} if f in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"core pulled in: {out}"
