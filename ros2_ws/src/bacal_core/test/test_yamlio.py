"""YAML plumbing: plain values, atomic writes, and the one path-or-text rule."""

from pathlib import Path

import numpy as np
import pytest

from bacal_core.files.yamlio import (load_mapping, load_yaml, plain, read_source,
                                     write_atomically, YamlSourceError)


def test_plain_turns_numpy_and_tuples_into_yaml_types():
    value = plain({1: np.float64(2.5), 'a': (np.int64(3), np.eye(2))})
    assert value == {1: 2.5, 'a': [3, [[1.0, 0.0], [0.0, 1.0]]]}
    assert type(value[1]) is float and type(value['a'][0]) is int


def test_write_atomically_leaves_only_the_file(tmp_path):
    path = tmp_path / 'sub' / 'out.yaml'
    write_atomically(path, 'a: 1\n')
    assert path.read_text() == 'a: 1\n'
    assert [p.name for p in path.parent.iterdir()] == ['out.yaml']


def test_a_string_with_a_newline_is_text_and_anything_else_a_path(tmp_path):
    assert read_source('a: 1\n', 'truth') == ('a: 1\n', 'truth text')
    (tmp_path / 'f.yaml').write_text('a: 2\n')
    assert load_yaml(str(tmp_path / 'f.yaml'), 'truth') == ({'a': 2}, str(tmp_path / 'f.yaml'))
    assert load_mapping(tmp_path / 'f.yaml', 'truth')[0] == {'a': 2}
    with pytest.raises(YamlSourceError, match=r'a: 1: no such truth file'):
        read_source('a: 1', 'truth')


def test_errors_name_the_source(tmp_path):
    with pytest.raises(YamlSourceError, match=r'nope.yaml: no such scenario file'):
        read_source(Path(tmp_path / 'nope.yaml'), 'scenario')
    with pytest.raises(YamlSourceError, match=r'^parameter text: not valid YAML: '):
        load_yaml('a: [1,\n', 'parameter')
    with pytest.raises(YamlSourceError, match=r'truth text: expected a YAML mapping, got list'):
        load_mapping('- 1\n', 'truth')
