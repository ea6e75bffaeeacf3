"""Link supervision: failure counting, dropping and the capped exponential backoff."""

import pytest

from bacal_turntable.link import CONNECTED, DOWN, LinkMonitor


def test_backoff_doubles_up_to_the_cap_and_resets_on_connect():
    link = LinkMonitor(reconnect_min_s=0.5, reconnect_max_s=3.0, max_failures=3)
    delays = [link.open_failed('no such port', now_s=10.0) for _ in range(6)]
    assert delays == [0.5, 1.0, 2.0, 3.0, 3.0, 3.0]
    assert link.open_failures == 6
    assert link.next_attempt_s == pytest.approx(13.0)
    assert not link.due(12.9) and link.due(13.0)
    link.connected()
    assert link.state == CONNECTED and link.connects == 1 and link.reconnects == 0
    assert link.delay_s == 0.5


def test_port_error_drops_the_link_at_once_and_schedules_the_first_retry():
    link = LinkMonitor(0.25, 8.0, 3)
    link.connected()
    assert link.failed('port', 'EIO', now_s=100.0) is True
    assert link.state == DOWN and link.drops == 1 and link.errors['port'] == 1
    assert link.next_attempt_s == pytest.approx(100.25)
    assert link.last_error == 'port: EIO'
    link.connected()
    assert link.reconnects == 1


def test_other_failures_drop_the_link_after_max_failures_in_a_row():
    link = LinkMonitor(0.5, 8.0, max_failures=3)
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
        LinkMonitor(0.5, 8.0, 3).failed('cosmic', 'ray', 0.0)


def test_reconnect_min_must_be_positive():
    with pytest.raises(ValueError, match=r'reconnect_min_s must be a positive number .* got 0'):
        LinkMonitor(0.0, 8.0, 3)


def test_reconnect_max_must_not_be_below_min():
    with pytest.raises(ValueError, match=r'reconnect_max_s must be at least reconnect_min_s=2'):
        LinkMonitor(2.0, 1.0, 3)


def test_max_failures_must_be_at_least_one():
    with pytest.raises(ValueError, match=r'max_failures must be at least 1, got 0'):
        LinkMonitor(0.5, 8.0, 0)
