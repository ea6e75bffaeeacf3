"""Tests of the schemas: rosbag2's ros2msg text and type hashes, found via AMENT_PREFIX_PATH."""

from pathlib import Path

import pytest

from bacal_core.recording.schema import (interface_file, message_definition, SEPARATOR,
                                         type_description_hash)


def test_schema_text_is_built_like_rosbag2():
    text = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    parts = text.split('\n' + SEPARATOR)
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    share = Path(interface_file('diagnostic_msgs/msg/DiagnosticArray', '.msg')).parent
    assert parts[0] == (share / 'DiagnosticArray.msg').read_text()
    assert parts[2].split('\n', 1)[1] == (share / 'KeyValue.msg').read_text()


def test_unknown_types_are_named():
    with pytest.raises(ValueError, match="'no_such_msgs/msg/Thing'.*not installed"):
        message_definition('no_such_msgs/msg/Thing')
    with pytest.raises(ValueError, match="'std_msgs/msg/NoSuch'.*NoSuch.msg"):
        message_definition('std_msgs/msg/NoSuch')
    with pytest.raises(ValueError, match="'JointState' is not pkg/msg/Type"):
        type_description_hash('JointState')


def test_interfaces_are_found_in_the_first_prefix_that_indexes_the_package(tmp_path,
                                                                           monkeypatch):
    for prefix, text in (('a', 'uint8 a\n'), ('b', 'uint8 b\nfake_msgs/Inner inner\n')):
        share = tmp_path / prefix / 'share'
        (share / 'fake_msgs' / 'msg').mkdir(parents=True)
        (share / 'fake_msgs' / 'msg' / 'Outer.msg').write_text(text)
        (share / 'fake_msgs' / 'msg' / 'Inner.msg').write_text('float64 x\n')
    (tmp_path / 'b' / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(
        parents=True)
    (tmp_path / 'b' / 'share' / 'ament_index' / 'resource_index' / 'packages'
     / 'fake_msgs').write_text('')
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{tmp_path / "a"}:{tmp_path / "b"}')
    assert message_definition('fake_msgs/msg/Outer') == (
        'uint8 b\nfake_msgs/Inner inner\n\n' + SEPARATOR + 'MSG: fake_msgs/Inner\nfloat64 x\n')
    monkeypatch.delenv('AMENT_PREFIX_PATH')
    with pytest.raises(ValueError, match="package 'fake_msgs' is not installed .*"
                                         'AMENT_PREFIX_PATH is not set'):
        message_definition('fake_msgs/msg/Outer')
