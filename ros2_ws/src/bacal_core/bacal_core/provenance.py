"""Which software produced a result: stamped into recordings and calibration files."""

import functools
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
import subprocess


@functools.lru_cache(maxsize=1)
def software_version() -> str:
    """Return ``git <describe>`` of the checkout this runs from, else the installed version.

    ``git describe --always --dirty --tags`` of the directory holding this module (the source
    tree, or a workspace install inside a checkout); outside any checkout the version of the
    installed ``bacal_core`` distribution. Asked once per process.
    """
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(['git', 'describe', '--always', '--dirty', '--tags'], cwd=here,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return f'git {out.stdout.strip()}'
    except (OSError, subprocess.TimeoutExpired):
        pass
    try:
        return f'bacal_core {version("bacal_core")}'
    except PackageNotFoundError:
        return 'unknown (no git checkout, no package metadata)'
