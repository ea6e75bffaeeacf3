"""``./bacal run`` at a table with a display only: the operator's readings become its link.

The stand file selects it: the turntable driver's ``protocol`` is ``bacal-display/1`` (in a
``turntable_driver`` or ``/**`` section) and the estimator's ``second_reading_tolerance_arcsec``
is > 0 (one without the other is refused). Without ``--turntable-port`` the runner then makes a
pseudo-terminal, ``DIR/operator-tty``, as the driver's port (`ReadingPort`), and asks at its
prompts for the reading the display shows: once before the block is mounted, when the table is
set at each position (states ``moving``, ``waiting_for_move``) and when the averaging there has
ended (``waiting_for_reading``); `ReadingPrompts` decides which status asks for which. Each
answer is checked (`bacal_turntable.display.parse_reading`) and written to the pty as typed.
With ``--turntable-port`` something else types into that port (the virtual stand's operator).
"""

import os
from pathlib import Path
import tty
from typing import Any, Callable

from bacal_core.run.config import load_parameter_file, StandConfigError
from bacal_core.run.status import RunStatus
from bacal_turntable.display import NAME as DISPLAY_DIALECT, parse_reading

DRIVER_NODE = 'turntable_driver'
PORT_NAME = 'operator-tty'


class DisplayTableError(ValueError):
    """The stand file selects the display-only table inconsistently; the message says how."""


def turntable_protocol(data: Any) -> str | None:
    """Return the turntable driver's ``protocol`` in a parsed stand file, None when not set."""
    if not isinstance(data, dict):
        return None
    found = None
    for key in ('/**', DRIVER_NODE, '/' + DRIVER_NODE):
        body = data.get(key)
        params = body.get('ros__parameters') if isinstance(body, dict) else None
        if isinstance(params, dict) and 'protocol' in params:
            found = str(params['protocol'])
    return found


def display_tolerance(path: Path, data: Any) -> float | None:
    """Return the second-reading tolerance [arcsec] of a display-only table, None otherwise.

    Raises
    ------
    DisplayTableError
        If the stand file sets ``bacal-display/1`` without a tolerance > 0.
    """
    if turntable_protocol(data) != DISPLAY_DIALECT:
        return None
    try:
        tolerance = float(load_parameter_file(path).get('second_reading_tolerance_arcsec', 0.0))
    except StandConfigError as exc:
        raise DisplayTableError(str(exc)) from None
    if tolerance <= 0.0:
        raise DisplayTableError(f'{path}: the turntable protocol is {DISPLAY_DIALECT} but '
                                'second_reading_tolerance_arcsec is 0; set it (e.g. 2.0) so '
                                'that each dwell waits for its second reading')
    return tolerance


def ask_reading(prompt: str, ask: Callable[[str], str] = input) -> str:
    """Ask until the operator types a reading; return it as typed (stripped)."""
    while True:
        text = ask(prompt)
        try:
            parse_reading(text)
            return text.strip()
        except ValueError as exc:
            print(f'  {exc}; try again')


class ReadingPort:
    """The pty the driver of a display-only table reads: a symlink ``link`` to its slave."""

    def __init__(self, link: Path) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.link = link
        link.unlink(missing_ok=True)
        link.symlink_to(os.ttyname(self._slave))

    def send(self, reading: str) -> None:
        """Write one reading line."""
        os.write(self.master, reading.encode('utf-8') + b'\n')

    def close(self) -> None:
        """Remove the symlink and close the pty."""
        self.link.unlink(missing_ok=True)
        os.close(self.master)
        os.close(self._slave)

    def __enter__(self) -> 'ReadingPort':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ReadingPrompts:
    """Which status asks the operator for a reading, once each (pure)."""

    def __init__(self) -> None:
        self._asked: tuple[Any, ...] | None = None

    def prompt(self, status: RunStatus, face: int) -> str | None:
        """Return the prompt ``status`` calls for with the block on ``face``, or None."""
        if status.face != face or face not in (1, 2):
            return None
        done = (status.accepted or 0) + (status.rejected or 0)
        if status.state == 'waiting_for_reading':
            key: tuple[Any, ...] = ('second', done)
            where = status.current_angle_deg
            text = (f'Averaging at {where:+.4f}° is over: type the reading the display shows '
                    'now: ' if where is not None else 'Averaging is over: type the reading: ')
        elif status.state in ('moving', 'waiting_for_move') and \
                status.next_angle_deg is not None:
            key = ('set', done, round(status.next_angle_deg, 6))
            text = (f'Turn the table to {status.next_angle_deg:+.4f}°; when it is set, type the '
                    'reading the display shows: ')
        else:
            return None
        if key == self._asked:
            return None
        self._asked = key
        return text
