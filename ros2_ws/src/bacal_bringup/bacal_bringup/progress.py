"""Terminal view of a run's progress, from the ``/bacal/run/status`` YAML (DESIGN.md §5).

On a TTY the view is a block of a few lines redrawn in place (plain ANSI: cursor up, erase line):
a progress bar with positions done / total, the face mounted and the face the plan needs, the
current and next angle, the dwell countdown, the ETA and the warning counters. Events (a face
change, a new warning, a state change) are printed as lines above the block. When the stream is
not a TTY only the event lines are written, one per event, so logs stay readable.

The status is a ``bacal_core.run.status.RunStatus``, the one definition of the message the
estimator node publishes (``RunStatus.parse`` reads it).

Pure: no rclpy.
"""

import math
from typing import TextIO

from bacal_core.run.status import RunStatus

STATE_TEXT = {
    'waiting_for_data': 'waiting for table and accelerometer data',
    'no_face': 'block not mounted',
    'moving': 'table moving',
    'waiting_for_move': 'turn the table to the next angle',
    'settling': 'settling',
    'averaging': 'averaging',
    'complete': 'plan complete',
}


def clock(seconds: float | None) -> str:
    """Format a duration as ``h:mm:ss`` (``m:ss`` under an hour); ``--`` when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return '--'
    total = int(round(max(0.0, seconds)))
    h, rest = divmod(total, 3600)
    m, s = divmod(rest, 60)
    return f'{h}:{m:02d}:{s:02d}' if h else f'{m}:{s:02d}'


def _angle(value: float | None) -> str:
    return '--' if value is None else f'{value:+.3f}°'


def bar(done: int, total: int, width: int) -> str:
    """Return a ``[####....]`` bar of ``width`` cells (brackets included)."""
    cells = max(1, width - 2)
    filled = 0 if total <= 0 else min(cells, int(cells * done / total))
    return '[' + '#' * filled + '.' * (cells - filled) + ']'


def render_lines(status: RunStatus, width: int = 80, speed: float | None = None) -> list[str]:
    """
    Lay out the progress block for one status.

    Parameters
    ----------
    status : RunStatus
        The latest status.
    width : int
        Terminal width in columns; lines are cut to it.
    speed : float, optional
        Simulation speed factor; when given the ETA is also shown in wall time.

    Returns
    -------
    list of str
        The lines of the block, without newlines.
    """
    done, total = status.positions_done, status.positions_total
    counts = f' {done}/{total} positions'
    head = f'{bar(done, total, max(10, min(50, width - len(counts) - 1)))}{counts}'
    faces = '  '.join(f'face {f}: {status.done.get(f, 0)}/{n}'
                      for f, n in sorted(status.total.items()))
    state = STATE_TEXT.get(status.state, status.state.replace('_', ' '))
    mounted = 'not mounted' if status.face == 0 else f'face {status.face}'
    need = ''
    if status.face_request not in (None, 0) and status.face_request != status.face:
        need = f' — mount the block on face {status.face_request}'
    line2 = f'{faces}   block: {mounted}{need}   {state}'
    phase = 'settle' if status.state == 'settling' else 'dwell'
    eta = clock(status.eta_s)
    if speed is not None and status.eta_s is not None and speed > 0:
        eta += f' run time, {clock(status.eta_s / speed)} wall'
    line3 = (f'angle {_angle(status.current_angle_deg)}   next {_angle(status.next_angle_deg)}'
             f'   {phase} {clock(status.dwell_countdown_s)} left   ETA {eta}')
    if status.warnings:
        line4 = 'warnings: ' + ', '.join(f'{k}: {v}' for k, v in sorted(status.warnings.items()))
    else:
        line4 = 'warnings: none'
    if status.clock_stalled_s is not None:
        line4 = f'/clock STALLED {status.clock_stalled_s:.0f} s (wall)   {line4}'
    return [line[:width] for line in (head, line2, line3, line4)]


def event_lines(previous: RunStatus | None, status: RunStatus,
                t0: float | None = None) -> list[str]:
    """Return one line per event between two statuses (face, state, progress, warnings).

    Lines start with the run time ``[h:mm:ss]`` since ``t0`` (the status ``time`` of the first
    status shown) when both are known.
    """
    lines = []
    stamp = '' if status.time is None or t0 is None else f'[{clock(status.time - t0):>7s}] '
    if previous is None or status.face != previous.face:
        lines.append(f'{stamp}block ' + ('not mounted' if status.face == 0
                                         else f'mounted on face {status.face}'))
    if previous is None or status.state != previous.state:
        text = STATE_TEXT.get(status.state, status.state.replace('_', ' '))
        angle = status.current_angle_deg
        where = '' if angle is None else f' at {_angle(angle)}'
        nxt = ('' if status.state != 'waiting_for_move' or status.next_angle_deg is None
               else f', next {_angle(status.next_angle_deg)}')
        lines.append(f'{stamp}{text}{where}{nxt}')
    if previous is not None and status.positions_done != previous.positions_done:
        lines.append(f'{stamp}position done: {status.positions_done}/{status.positions_total}, '
                     f'ETA {clock(status.eta_s)}')
    stalled = status.clock_stalled_s
    if (stalled is None) != (previous is None or previous.clock_stalled_s is None):
        lines.append(f'{stamp}/clock running again' if stalled is None else
                     f'{stamp}/clock stalled: not advanced for {stalled:.1f} s (wall)')
    old = {} if previous is None else previous.warnings
    for name, count in sorted(status.warnings.items()):
        if count > old.get(name, 0):
            lines.append(f'{stamp}warning: {name}: {count}')
    return lines


class ProgressView:
    """Draw statuses on a stream: in place on a TTY, one line per event otherwise.

    Parameters
    ----------
    stream : text stream
        Where to draw (usually ``sys.stdout``).
    tty : bool
        Redraw in place (ANSI) if True, else write event lines only.
    width : int
        Terminal width in columns.
    speed : float, optional
        Simulation speed factor, to show the ETA in wall time too.
    """

    def __init__(self, stream: TextIO, tty: bool, width: int = 80,
                 speed: float | None = None) -> None:
        self.stream = stream
        self.tty = tty
        self.width = width
        self.speed = speed
        self.last: RunStatus | None = None
        self.t0: float | None = None
        self.closed_stream = False
        self._drawn = 0

    def _write(self, text: str) -> None:
        # A closed terminal (SIGHUP, a broken pipe) must not stop the run from shutting down.
        if not self.closed_stream:
            try:
                self.stream.write(text)
            except (OSError, ValueError):
                self.closed_stream = True

    def _flush(self) -> None:
        if not self.closed_stream:
            try:
                self.stream.flush()
            except (OSError, ValueError):
                self.closed_stream = True

    def _erase(self) -> None:
        if self._drawn:
            self._write(f'\x1b[{self._drawn}F' + '\x1b[2K\n' * self._drawn
                        + f'\x1b[{self._drawn}F')
            self._drawn = 0

    def _draw(self) -> None:
        if self.tty and self.last is not None:
            lines = render_lines(self.last, self.width, self.speed)
            self._write(''.join(f'\x1b[2K{line}\n' for line in lines))
            self._drawn = len(lines)

    def message(self, text: str) -> None:
        """Print a line above the progress block (or just the line when not a TTY)."""
        if self.tty:
            self._erase()
            self._write(text + '\n')
            self._draw()
        else:
            self._write(text + '\n')
        self._flush()

    def update(self, status: RunStatus) -> None:
        """Show a new status."""
        if self.t0 is None:
            self.t0 = status.time
        events = event_lines(self.last, status, self.t0)
        self.last = status
        if self.tty:
            self._erase()
            for line in events:
                self._write(line + '\n')
            self._draw()
        else:
            for line in events:
                self._write(line + '\n')
        self._flush()

    def close(self) -> None:
        """Leave the last block on screen and stop redrawing."""
        self._drawn = 0
        self._flush()
