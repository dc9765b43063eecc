"""The README's two set-up commands, on a clean virtual environment (slow: ~2 minutes).

The install halves of both commands run as written; the main job runs two of its
experiments (``reproduce --only four_cell contact_walls``, at the README's default size),
and the test command runs one test module (running the whole suite from inside itself would
recurse).
"""

import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, re.S)
    commands = [line for block in blocks[:2] for line in block.splitlines()
                if line and not line.startswith("#")]
    assert len(commands) == 2, commands
    return commands


@pytest.mark.slow
def test_readme_commands_work_in_a_clean_virtual_environment(tmp_path):
    main_command, test_command = readme_commands()
    assert main_command == "python3 -m pip install . && pwaqr-drake reproduce --out results"
    assert test_command == 'python3 -m pip install -q -e ".[test]" && python3 -m pytest -q'
    environment_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(environment_dir)
    bin_dir = environment_dir / "bin"
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
           "VIRTUAL_ENV": str(environment_dir), "MPLBACKEND": "Agg"}
    env.pop("PYTHONPATH", None)
    work = tmp_path / "work"
    work.mkdir()

    def run(command, cwd):
        completed = subprocess.run(command, shell=True, cwd=cwd, env=env, capture_output=True,
                                   text=True, timeout=1500)
        assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
        return completed.stdout

    install, _ = main_command.split(" && ")
    run(f"{install.replace('install .', f'install -q {ROOT}')}", work)
    python = bin_dir / "python3"
    location = run(f"{python} -c 'import pwaqr_drake, pwaqr_drake.systems.four_cell as m; "
                   "print(m.__file__)'", work)
    assert str(environment_dir) in location           # installed, not the source tree
    printed = run("pwaqr-drake reproduce --out results --only four_cell contact_walls", work)
    assert "| four_cell | quick | SDP2 cost from [-4, -5] | 143.546" in printed
    assert (work / "results" / "report.md").exists()

    test_install, _ = test_command.split(" && ")
    run(test_install, ROOT)
    run(f"{python} -m pytest -q -p no:cacheprovider tests/test_pwa.py", ROOT)
    assert sys.executable != str(python)
