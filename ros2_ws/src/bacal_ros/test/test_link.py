"""Link supervision: failure counting, dropping and the capped exponential backoff."""

import pytest

from bacal_ros.link import Backoff, CONNECTED, DOWN, LinkMonitor, PORT

TABLE_KINDS = ('timeout', 'reply', 'device', 'framing', PORT)


def test_backoff_doubles_up_to_the_cap_and_resets():
    backoff = Backoff(0.25, 1.5)
    assert [backoff.next_delay() for _ in range(5)] == [0.25, 0.5, 1.0, 1.5, 1.5]
    assert backoff.attempts == 5
    backoff.reset()
    assert backoff.attempts == 0 and backoff.next_delay() == 0.25


def test_backoff_does_not_overflow():
    backoff = Backoff(0.1, 10.0)
    for _ in range(5000):
        delay = backoff.next_delay()
    assert delay == 10.0


@pytest.mark.parametrize('args, match', [
    ((0.0, 8.0), r'reconnect_min_s must be a positive number of seconds, got 0\.0'),
    ((float('inf'), 8.0), r'reconnect_min_s must be a positive number .* got inf'),
    ((2.0, 1.0), r'reconnect_max_s must be at least reconnect_min_s=2\.0, got 1\.0'),
    ((0.5, float('nan')), r'reconnect_max_s must be at least .* got nan'),
])
def test_backoff_validation_names_the_parameter_and_value(args, match):
    with pytest.raises(ValueError, match=match):
        Backoff(*args)


def test_failed_opens_back_off_and_a_connect_resets():
    link = LinkMonitor(reconnect_min_s=0.5, reconnect_max_s=3.0, max_failures=3)
    delays = [link.open_failed('no such port', now_s=10.0) for _ in range(6)]
    assert delays == [0.5, 1.0, 2.0, 3.0, 3.0, 3.0]
    assert link.open_failures == 6
    assert link.next_attempt_s == pytest.approx(13.0)
    assert not link.due(12.9) and link.due(13.0)
    assert link.wait_s(12.5) == pytest.approx(0.5) and link.wait_s(14.0) == 0.0
    link.connected()
    assert link.state == CONNECTED and link.connects == 1 and link.reconnects == 0
    assert link.delay_s == 0.5 and link.wait_s(0.0) == 0.0 and not link.due(20.0)


def test_port_error_drops_the_link_at_once_and_schedules_the_first_retry():
    link = LinkMonitor(0.25, 8.0, 3, TABLE_KINDS)
    link.connected()
    assert link.failed(PORT, 'EIO', now_s=100.0) is True
    assert link.state == DOWN and link.drops == 1 and link.errors[PORT] == 1
    assert link.next_attempt_s == pytest.approx(100.25)
    assert link.last_error == 'port: EIO'
    link.connected()
    assert link.reconnects == 1


def test_a_stream_link_counts_only_port_failures():
    link = LinkMonitor(0.2, 5.0)
    link.connected()
    assert link.failed(PORT, 'read failed', now_s=1.0) is True
    assert link.errors == {PORT: 1} and link.drops == 1
    with pytest.raises(ValueError, match=r"kind must be one of \('port',\), got 'timeout'"):
        link.failed('timeout', 'no reply', 2.0)


def test_other_failures_drop_the_link_after_max_failures_in_a_row():
    link = LinkMonitor(0.5, 8.0, max_failures=3, kinds=TABLE_KINDS)
    link.connected()
    assert link.failed('timeout', 'no reply', 1.0) is False
    link.succeeded()
    assert link.failed('reply', 'garbled', 2.0) is False
    assert link.failed('timeout', 'no reply', 3.0) is False
    assert link.failed('device', '-100', 4.0) is True
    assert link.errors == {'timeout': 2, 'reply': 1, 'device': 1, 'framing': 0, 'port': 0}
    assert link.readings == 1 and link.drops == 1


def test_unknown_failure_kind_is_refused():
    with pytest.raises(ValueError, match=r"kind must be one of .* got 'cosmic'"):
        LinkMonitor(0.5, 8.0, 3, TABLE_KINDS).failed('cosmic', 'ray', 0.0)


def test_reconnect_min_must_be_positive():
    with pytest.raises(ValueError, match=r'reconnect_min_s must be a positive number .* got 0'):
        LinkMonitor(0.0, 8.0, 3)


def test_reconnect_max_must_not_be_below_min():
    with pytest.raises(ValueError, match=r'reconnect_max_s must be at least reconnect_min_s=2'):
        LinkMonitor(2.0, 1.0, 3)


def test_max_failures_must_be_at_least_one():
    with pytest.raises(ValueError, match=r'max_failures must be at least 1, got 0'):
        LinkMonitor(0.5, 8.0, 0)


def test_kinds_must_include_the_port():
    with pytest.raises(ValueError, match=r"kinds must include 'port', got \('timeout',\)"):
        LinkMonitor(0.5, 8.0, 3, ('timeout',))
