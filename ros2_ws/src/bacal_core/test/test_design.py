"""Tests of the ``design`` command-line tool (plan accuracy, docs/method.md §6.4)."""

import re

import pytest

from bacal_core.tools import design as design_cli


def envelope_row(text: str, label: str) -> list[float]:
    line = next(ln for ln in text.splitlines() if ln.startswith(label))
    return [float(v) for v in re.findall(r'\d+\.\d+', line)]


def test_thesis_design_at_one_microg_prints_method_6_4():
    text = design_cli.run(['--step-deg', '15', '--averaging-s', '200', '--sigma-a-ug', '1'])
    assert 'plan thesis: 28 positions (14 on face 1, 14 on face 2)' in text
    row = envelope_row(text, 'all')
    assert max(row[0:3]) == pytest.approx(1.85, abs=0.03)   # max over the ±10° cap
    assert max(row[6:9]) == pytest.approx(2.05, abs=0.03)   # max over the ±45° cap
    noise = envelope_row(text, 'noise only')
    assert max(noise[0:3]) == pytest.approx(0.68, abs=0.03)
    assert re.search(r'^m_x\s+ppm\s+\S+\s+1\.6\d+\s+5\s+yes$', text, re.MULTILINE)


def test_longer_averaging_helps_little():
    short = envelope_row(design_cli.run(['--averaging-s', '50']), 'all')
    long = envelope_row(design_cli.run(['--averaging-s', '800']), 'all')
    assert max(short[0:3]) == pytest.approx(1.94, rel=0.03)
    assert max(long[0:3]) == pytest.approx(1.80, rel=0.03)


def test_bad_step_is_one_line_and_status_1(capsys):
    assert design_cli.main(['--step-deg', '7']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert err.startswith('design: half_range_deg=45 is not a whole number of step_deg=7')
