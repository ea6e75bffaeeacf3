"""Tests of the recorder's choices: topics, the --params-file lookup, the stored metadata."""

import datetime

import pytest

from bacal_core.recording.selection import (check_topics, default_output, DEFAULT_TOPICS,
                                            is_launch_temporary, known_topics,
                                            params_files_from_args, run_metadata, wanted)
from bacal_core.run import topics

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


def test_the_contract_topics_and_rosout_are_known_from_the_start():
    known = known_topics(DEFAULT_TOPICS)
    assert known[topics.FACE] == ('std_msgs/msg/UInt8', 'latched')
    assert known['/rosout'] == ('rcl_interfaces/msg/Log', 'rosout')
    assert {topics.ANGLE, topics.SPECIFIC_FORCE, topics.RESULT, topics.STATUS,
            topics.RUN_INPUTS, topics.DIAGNOSTICS} <= set(known)
    assert set(known_topics(['/bacal/run'])) == {topics.FACE, topics.FACE_REQUEST,
                                                 topics.NEXT_ANGLE, topics.STATUS}


def test_a_launch_temporary_params_file_is_never_the_stand_file(tmp_path):
    stand = tmp_path / 'stand.yaml'
    stand.write_text('/**:\n  ros__parameters: {gamma_deg: 45.0}\n')
    launch_tmp = tmp_path / 'launch_params_k2j4x9'
    launch_tmp.write_text('/**:\n  ros__parameters: {output_dir: /tmp/run}\n')
    assert is_launch_temporary(str(launch_tmp)) and not is_launch_temporary(str(stand))
    # what launch_ros passes: the file given as a path, then the node's dict as a temporary
    argv = ['recorder', '--ros-args', '--params-file', str(stand), '--params-file',
            str(launch_tmp)]
    custom = run_metadata('', '', argv, STARTED)
    assert custom['stand_parameters'] == stand.read_text()
    assert custom['stand_params_file'] == str(stand.resolve())
    only_tmp = ['recorder', '--ros-args', '--params-file', str(launch_tmp)]
    assert 'stand_parameters' not in run_metadata('', '', only_tmp, STARTED)
