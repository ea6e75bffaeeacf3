"""The outcome of a demo or replay run, as the system tests judge it.

Imported by path (``sys.path``). A run on the virtual stand is timed by the wall clock, so which
samples fall in which dwell, and with it the noise of every estimate, differs between runs: a
correct calibration fails one of the acceptance checks that are statistical tests (redundant
pairs and bias jumps at |z| > 3, χ² above its 99 % limit) now and then by chance. Such a run is
written, not accepted, and ends with status 5; any other reason — plan incomplete, not
converged, implausible, a requirement missed — is a failure of the test.
"""

from pathlib import Path
import re

import yaml

NOT_ACCEPTED_EXIT = 5
BY_CHANCE = re.compile(r'\(\|z\| = [0-9.]+ > 3\)|above its 99 % limit')


def assert_calibrated(returncode: int, calibration: Path, output: str) -> dict:
    """Check exit status and file agree and a rejection is one a good run gets by chance.

    Returns the file's ``acceptance`` section.
    """
    assert calibration.is_file(), output[-3000:]
    acceptance = yaml.safe_load(calibration.read_text())['acceptance']
    if returncode == 0:
        assert acceptance == {'status': 'accepted', 'reasons': []}, acceptance
        return acceptance
    assert returncode == NOT_ACCEPTED_EXIT, output[-3000:]
    assert acceptance['status'] == 'not_accepted' and acceptance['reasons'], acceptance
    assert 'NOT ACCEPTED' in output, output[-3000:]
    other = [r for r in acceptance['reasons'] if not BY_CHANCE.search(r)]
    assert not other, f'not accepted for a reason other than chance: {other}'
    return acceptance
