"""Commands start quietly: no MuJoCo warning about our deliberate empty attach prefix, no MUJOCO_LOG.TXT."""
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# What `cyboracket console` does at start (the runtime's scene and the viewer's display model), then
# a real MuJoCo warning (NaN qpos): the scene's handler is scoped to its attach, so that one still
# reaches whatever handler is installed afterwards.
CODE = """
import mujoco
from sim.scene import SceneConfig, build_scene
build_scene(SceneConfig())
build_scene(SceneConfig())
assert mujoco.get_mju_user_warning() is None
seen = []
mujoco.set_mju_user_warning(seen.append)
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody></mujoco>')
d = mujoco.MjData(m)
d.qpos[0] = float('nan')
mujoco.mj_checkPos(m, d)
assert seen and 'QPOS' in seen[0], seen
"""


def test_scene_builds_print_no_mujoco_warning_and_leave_no_log_file(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    done = subprocess.run([sys.executable, "-c", CODE], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert "empty prefix" not in done.stdout + done.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
