"""Tests of the progress view (no ROS)."""

import io

import yaml

from bacal_bringup import progress
from bacal_core.run.status import RunStatus


def status_text(**changes) -> str:
    raw = {'state': 'averaging', 'time': 1234.5, 'face': 1, 'face_request': 1,
           'plan': 'thesis', 'positions_done': {1: 5, 2: 0}, 'positions_total': {1: 14, 2: 14},
           'current_angle_deg': 30.0, 'next_angle_deg': 45.0, 'dwell_countdown_s': 75.2,
           'eta_s': 5800.0, 'dwells_accepted': 5, 'dwells_rejected': 0, 'warnings': {}}
    raw.update(changes)
    return yaml.safe_dump(raw)


def test_render_shows_bar_counts_angle_countdown_and_eta():
    lines = progress.render_lines(RunStatus.parse(status_text()), width=100, speed=50.0)
    assert lines[0].startswith('[') and lines[0].endswith(' 5/28 positions')
    assert lines[0].count('#') == int((len(lines[0].split(']')[0]) - 1) * 5 / 28)
    assert 'face 1: 5/14' in lines[1] and 'face 2: 0/14' in lines[1]
    assert 'angle +30.000°' in lines[2] and 'next +45.000°' in lines[2]
    assert 'dwell 1:15 left' in lines[2]
    assert 'ETA 1:36:40 run time, 1:56 wall' in lines[2]
    assert lines[3] == 'warnings: none'
    assert all(len(line) <= 100 for line in lines)


def test_render_asks_for_the_remount():
    s = RunStatus.parse(status_text(face=0, face_request=2, state='no_face'))
    assert 'block: not mounted — mount the block on face 2' in progress.render_lines(s, 120)[1]


def test_events_are_one_line_each_without_a_tty():
    out = io.StringIO()
    view = progress.ProgressView(out, tty=False)
    view.update(RunStatus.parse(status_text()))
    view.update(RunStatus.parse(status_text(dwell_countdown_s=10.0, time=1299.5)))
    view.update(RunStatus.parse(status_text(
        positions_done={1: 6, 2: 0}, state='waiting_for_move', time=1234.5 + 3725,
        warnings={'rejected dwells': 1})))
    lines = out.getvalue().splitlines()
    assert lines == [
        '[   0:00] block mounted on face 1',
        '[   0:00] averaging at +30.000°',
        '[1:02:05] turn the table to the next angle at +30.000°, next +45.000°',
        '[1:02:05] position done: 6/28, ETA 1:36:40',
        '[1:02:05] warning: rejected dwells: 1',
    ]
    assert '\x1b' not in out.getvalue()


def test_tty_view_redraws_in_place():
    out = io.StringIO()
    view = progress.ProgressView(out, tty=True, width=90)
    view.update(RunStatus.parse(status_text()))
    first = out.getvalue()
    view.update(RunStatus.parse(status_text(dwell_countdown_s=10.0)))
    second = out.getvalue()[len(first):]
    # the second draw moves up over the 4-line block, erases it and draws it again
    assert second.startswith('\x1b[4F')
    assert second.count('\x1b[2K') == 8
    assert 'dwell 0:10 left' in second


def test_clock_formats():
    assert progress.clock(None) == '--'
    assert progress.clock(59.6) == '1:00'
    assert progress.clock(3725) == '1:02:05'


def test_a_closed_stream_does_not_raise():
    out = io.StringIO()
    view = progress.ProgressView(out, tty=True)
    out.close()
    view.update(RunStatus.parse(status_text()))
    view.message('still here')
    view.close()
    assert view.closed_stream
