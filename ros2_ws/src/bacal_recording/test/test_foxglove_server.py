"""The Foxglove server's address rule: loopback unless a host is written out."""

import argparse

import pytest

from bacal_recording.foxglove_server import add_option, DEFAULT_HOST, DEFAULT_PORT, parse_address


@pytest.mark.parametrize('text, expected', [
    ('8765', ('127.0.0.1', 8765)),
    ('0', ('127.0.0.1', 0)),
    ('127.0.0.1:9000', ('127.0.0.1', 9000)),
    ('localhost:9000', ('localhost', 9000)),
    ('0.0.0.0:8765', ('0.0.0.0', 8765)),
    ('192.168.1.20:8765', ('192.168.1.20', 8765)),
    ('[::1]:8765', ('::1', 8765)),
    ('[::]:8765', ('::', 8765)),
])
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize('text, message', [
    (':8765', 'refusing to listen beyond loopback without an explicit host; write 0.0.0.0:8765'),
    ('*:8765', 'refusing to listen beyond loopback'),
    ('[]:8765', 'refusing to listen beyond loopback'),
    ('::1:8765', 'write an IPv6 host in brackets'),
    ('host:', 'is not [HOST:]PORT'),
    ('8765x', 'is not [HOST:]PORT'),
    ('70000', 'port 70000 is not 0…65535'),
])
def test_parse_address_refuses(text, message):
    with pytest.raises(ValueError, match=message.replace('[', r'\[').replace(']', r'\]')):
        parse_address(text)


def parse(argv):
    parser = argparse.ArgumentParser(prog='demo')
    add_option(parser)
    return parser.parse_args(argv).foxglove


def test_the_option_defaults_to_loopback_8765_and_names_the_host_it_was_given():
    assert parse([]) is None
    assert parse(['--foxglove']) == f'{DEFAULT_HOST}:{DEFAULT_PORT}' == '127.0.0.1:8765'
    assert parse(['--foxglove', '9000']) == '127.0.0.1:9000'
    assert parse(['--foxglove', '0.0.0.0:9000']) == '0.0.0.0:9000'
    assert parse(['--foxglove', '[::1]:9000']) == '[::1]:9000'


def test_the_option_refuses_an_empty_host_with_one_line(capsys):
    with pytest.raises(SystemExit) as stop:
        parse(['--foxglove', ':9000'])
    assert stop.value.code == 2
    assert 'refusing to listen beyond loopback without an explicit host' in capsys.readouterr().err
