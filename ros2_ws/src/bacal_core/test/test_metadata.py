"""Tests of metadata.yaml reading: rejected files are named, older QoS forms normalised."""

import pytest

from bacal_core.recording.errors import BagFormatError
from bacal_core.recording.metadata import INFINITE_DURATION, parse_qos_profiles
from bacal_core.recording.reader import Bag


def test_unparsable_metadata_is_a_bag_format_error(tmp_path):
    (tmp_path / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    with pytest.raises(BagFormatError, match=r'metadata\.yaml: not valid YAML'):
        Bag(tmp_path)


def test_an_unknown_storage_is_a_bag_format_error(tmp_path):
    (tmp_path / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: hdf5\n')
    with pytest.raises(BagFormatError, match="storage_identifier 'hdf5' is not supported "
                                             r"\(only 'mcap' and 'sqlite3'\)"):
        Bag(tmp_path)


def test_version_8_qos_string_with_numeric_policies_reads_as_version_9():
    text = ('- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n'
            '  deadline: {sec: 9223372036, nsec: 854775807}\n  liveliness: 1\n')
    (qos,) = parse_qos_profiles('m.yaml', '/bacal/run/face', text)
    assert (qos['history'], qos['reliability'], qos['durability'], qos['liveliness']) == (
        'keep_last', 'reliable', 'transient_local', 'automatic')
    assert qos['deadline'] == INFINITE_DURATION
    assert parse_qos_profiles('m.yaml', '/x', '') == ()
    with pytest.raises(BagFormatError, match='m.yaml: topic /x: offered_qos_profiles must be'):
        parse_qos_profiles('m.yaml', '/x', 'just text')
