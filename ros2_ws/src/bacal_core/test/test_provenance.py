"""Tests of software_version: the checkout's git describe, else the installed version."""

from pathlib import Path
import subprocess

import pytest

from bacal_core import provenance


def test_software_version_is_git_describe_of_the_checkout():
    provenance.software_version.cache_clear()
    described = subprocess.run(['git', 'describe', '--always', '--dirty', '--tags'],
                               cwd=Path(provenance.__file__).parent, capture_output=True,
                               text=True).stdout.strip()
    if not described:
        pytest.skip('bacal_core runs from outside a git checkout (a copied workspace)')
    assert provenance.software_version() == f'git {described}'


def test_software_version_without_git_is_the_installed_version(monkeypatch):
    def no_git(*args, **kwargs):
        raise FileNotFoundError('git')

    monkeypatch.setattr(provenance.subprocess, 'run', no_git)
    monkeypatch.setattr(provenance, 'version', lambda name: '9.9.9')
    provenance.software_version.cache_clear()
    try:
        assert provenance.software_version() == 'bacal_core 9.9.9'
    finally:
        provenance.software_version.cache_clear()
