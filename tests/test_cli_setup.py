"""scripts/setup.sh and .ci/run, driven with stub interpreters: where setup installs, and what CI runs.

The stubs record every call instead of installing anything; the real installs (Debian's
/usr/bin/python3 on a fresh copy, and inside an active venv) were checked by hand (see the report).
"""
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# A python3 stand-in. STUB_IN_ENV=1 makes it a venv's interpreter; `-m venv DIR` creates DIR/bin/python
# as a copy of itself. Every call is logged as "<argv0> <args>".
STUB_PYTHON = r"""#!/usr/bin/env bash
echo "$0 $*" >> "$STUB_LOG"
here="$(cd "$(dirname "$0")" && pwd)"
case "$*" in
    "-m venv "*) dir="${@: -1}"; mkdir -p "$dir/bin"; cp "$0" "$dir/bin/python"; exit 0 ;;
    --version) echo "Python 3.11.2"; exit 0 ;;
    *"sys.prefix != sys.base_prefix"*) [ "$STUB_IN_ENV" = 1 ]; exit $? ;;
    *"print(sys.prefix)"*) dirname "$here"; exit 0 ;;
    *) exit 0 ;;
esac
"""


def _stub(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    path.chmod(0o755)


@pytest.fixture
def copy(tmp_path):
    """The scripts and README in a scratch checkout, with stub python3, dpkg and apt-get first on PATH."""
    root = tmp_path / "repo"
    for rel in ("scripts/setup.sh", ".ci/run", "README.md"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / rel, root / rel)
    bin_dir = tmp_path / "bin"
    _stub(bin_dir / "python3", STUB_PYTHON)
    _stub(bin_dir / "dpkg", "#!/usr/bin/env bash\nexit 0\n")  # every system package "installed"
    _stub(bin_dir / "apt-get", '#!/usr/bin/env bash\necho "apt-get $*" >> "$STUB_LOG"\n')
    log = tmp_path / "calls.log"
    log.touch()
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(tmp_path), "STUB_LOG": str(log), "STUB_IN_ENV": "0"}
    return root, env, log


def _calls(log: Path) -> list[str]:
    return log.read_text().splitlines()


def test_outside_a_venv_setup_creates_dot_venv_and_installs_only_there(copy):
    root, env, log = copy
    done = subprocess.run(["bash", "scripts/setup.sh", "--test"], cwd=root, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    calls = _calls(log)
    assert any(c.endswith("python3 -m venv .venv") for c in calls)
    pip = [c for c in calls if " -m pip " in c]
    assert pip and all(c.startswith(".venv/bin/python ") for c in pip), pip  # never the system python's pip
    assert any('torch==2.13.0' in c for c in pip) and any('-e .[test]' in c for c in pip)
    assert (root / ".venv" / "bin" / "python").is_file()


def test_inside_an_active_venv_setup_installs_there_and_links_dot_venv(copy, tmp_path):
    root, env, log = copy
    active = tmp_path / "active-env"
    _stub(active / "bin" / "python", STUB_PYTHON)
    env = dict(env, STUB_IN_ENV="1", PYTHON=str(active / "bin" / "python"))
    done = subprocess.run(["bash", "scripts/setup.sh"], cwd=root, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    calls = _calls(log)
    assert not any("-m venv" in c for c in calls)
    pip = [c for c in calls if " -m pip " in c]
    assert pip and all(c.startswith(f"{active}/bin/python ") for c in pip), pip
    assert (root / ".venv").is_symlink() and (root / ".venv").resolve() == active.resolve()
    # The README's entry points work through the link.
    assert (root / ".venv" / "bin" / "python").resolve() == (active / "bin" / "python").resolve()


def test_ci_runs_the_readmes_exact_test_command(copy):
    root, env, log = copy
    readme_line = next(l for l in (REPO / "README.md").read_text().splitlines() if l.startswith("bash scripts/setup.sh --test && "))
    command = readme_line.split("#")[0].strip()
    # The README's commands use the project environment's entry points, which setup always provides.
    assert command == "bash scripts/setup.sh --test && .venv/bin/python -m pytest -q"
    done = subprocess.run(["bash", ".ci/run"], cwd=root, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    calls = _calls(log)
    assert calls[-1] == ".venv/bin/python -m pytest -q"  # the stub .venv's python ran the tests, last
    assert f"CI: {command}" in done.stdout
