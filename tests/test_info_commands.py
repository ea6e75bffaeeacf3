"""The installed info commands (``ros2 run bacal_recording info``, ``./bacal info``) at work.

Here rather than beside ``bacal_core.tools.info``: they run the repository's front door and the
built workspace, which ``colcon test`` of bacal_core alone does not have.
"""

import json
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'ros2_ws' / 'src' / 'bacal_core' / 'test'))
from test_info import write_layout  # noqa: E402, I100


@pytest.mark.parametrize('cmd', [['ros2_ws/install/bacal_recording/lib/bacal_recording/info'],
                                 ['./bacal', 'info']])
def test_the_installed_commands_describe_a_recording(tmp_path, cmd):
    bag = write_layout(tmp_path, 'split mcap')
    done = subprocess.run([*cmd, str(bag), '--json'], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)['topics']['/bacal/broken']['count'] == 3
    done = subprocess.run([*cmd, str(tmp_path / 'none')], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 3 and 'Traceback' not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith('info: ')
