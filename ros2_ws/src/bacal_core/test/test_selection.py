"""Tests of the recorder's choices: topics, the --params-file lookup, the stored metadata."""

import datetime

import pytest

from bacal_core.recording.selection import (check_topics, default_output,
                                            params_files_from_args, run_metadata, wanted)

STARTED = datetime.datetime(2026, 5, 9, 7, 35, 25, tzinfo=datetime.timezone.utc)


def test_recorder_topic_selection_and_params_file_lookup():
    assert wanted('/bacal/run/face', ['/bacal', '/diagnostics'])
    assert wanted('/diagnostics', ['/bacal', '/diagnostics'])
    assert not wanted('/bacalx/run', ['/bacal'])
    assert not wanted('/diagnostics_agg', ['/diagnostics'])
    argv = ['recorder', '--params-file', 'not-ros.yaml', '--ros-args', '--params-file',
            'a.yaml', '-p', 'x:=1', '--params-file', 'b.yaml', '--', '--params-file', 'c']
    assert params_files_from_args(argv) == ['a.yaml', 'b.yaml']


def test_topics_must_be_absolute_and_at_least_one():
    assert check_topics(('/bacal', '/diagnostics')) == ['/bacal', '/diagnostics']
    for bad in ([], ['bacal'], ['/bacal', 'diagnostics']):
        with pytest.raises(ValueError, match='topics must be absolute topic names'):
            check_topics(bad)


def test_run_metadata_stores_the_stand_file_given_last_on_the_command_line(tmp_path):
    stand = tmp_path / 'stand.yaml'
    stand.write_text('/**:\n  ros__parameters: {gamma_deg: 45.0}\n')
    argv = ['recorder', '--ros-args', '--params-file', 'recorder.yaml',
            '--params-file', str(stand)]
    custom = run_metadata('', 'short', argv, STARTED)
    assert custom['stand_parameters'] == stand.read_text()
    assert custom['stand_params_file'] == str(stand.resolve())
    assert custom['scenario'] == 'short'
    assert custom['started_utc'] == '2026-05-09T07:35:25+00:00'
    assert custom['recorder'] == 'bacal_recording/recorder'
    assert custom['software_version']
    assert set(run_metadata('', '', ['recorder'], STARTED)) == {
        'software_version', 'recorder', 'started_utc'}
    with pytest.raises(ValueError, match="stand_params_file '.*nowhere.yaml' cannot be read"):
        run_metadata(str(tmp_path / 'nowhere.yaml'), '', [], STARTED)
    assert default_output(datetime.datetime(2026, 5, 9, 7, 5, 3)) == 'rosbag2_2026_05_09-07_05_03'
