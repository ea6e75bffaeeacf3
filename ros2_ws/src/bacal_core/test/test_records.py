"""The estimator's records: dwell records and run inputs, written and parsed by one module."""

import math

import numpy as np
import pytest
import yaml

from bacal_core.run.records import (DwellRecord, format_dwell_records, RecordError, RunInput)


def record(**changes) -> DwellRecord:
    values: dict = {'index': 3, 'face': 2, 'accepted': True, 'reason': '', 't_start': 10.0,
                    't_end': 30.0, 'phi': math.radians(45.0), 'phi_std': 0.2e-6,
                    'y': np.array([0.1, 0.2, 9.8]), 'cov': np.eye(3) * 1e-10, 'n_windows': 40,
                    'n_angles': 200, 'variance_ratio': (1.0, 0.9, 1.1), 'plan_index': 5}
    values.update(changes)
    return DwellRecord(**values)


def test_a_dwell_record_round_trips_through_its_message():
    rec = record()
    again = DwellRecord.from_dict(yaml.safe_load(rec.to_yaml()))
    assert again.to_dict() == rec.to_dict()
    assert again.phi == pytest.approx(rec.phi, rel=1e-15)
    rejected = record(accepted=False, reason='table moved', phi=math.nan, phi_std=math.nan,
                      y=None, cov=None, variance_ratio=(), plan_index=None)
    assert DwellRecord.from_dict(rejected.to_dict()).to_dict() == rejected.to_dict()
    assert yaml.safe_load(format_dwell_records([rec, rejected]))[1]['phi_deg'] is None


def test_a_dwell_record_without_a_key_is_refused_by_name():
    doc = record().to_dict()
    del doc['n_windows']
    with pytest.raises(RecordError, match='dwell record: missing n_windows'):
        DwellRecord.from_dict(doc)


@pytest.mark.parametrize('entry', [
    RunInput('parameters', 5, parameters={'dwell_s': 200.0, 'level_arcsec': [0.5, 0.5]}),
    RunInput('face', 7, face=2),
    RunInput('first_data', 9, stream='accel'),
    RunInput('estimate', 11, reason='plan complete', dwells=(0, 1, 3)),
    RunInput('reset', 13),
])
def test_every_run_input_kind_round_trips(entry):
    assert RunInput.parse(entry.to_yaml()) == entry


@pytest.mark.parametrize('text,match', [
    ('kind: face\nface: 1\n', r'face entry without stamp_ns'),
    ('kind: face\nstamp_ns: 1.5\nface: 1\n', r'face entry without an integer stamp_ns'),
    ('kind: launch\nstamp_ns: 1\n', r'not a run-input entry'),
    ('[unclosed\n', r'not a run-input entry'),
])
def test_malformed_run_inputs_are_refused(text, match):
    with pytest.raises(RecordError, match=match):
        RunInput.parse(text)
