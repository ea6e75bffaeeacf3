"""Turntable dialect ``bacal-display/1``: a goniometer with a display only, read by the operator.

The thesis's table (УМ1-Ц class: a digital display of 0.4″ resolution, no data link) is read by
a person. The "link" of this dialect is the stream of readings the operator types, one per line,
into a pseudo-terminal that the driver opens as its port: ``./bacal run`` makes that pty and
writes each reading typed at its prompts, the virtual stand's operator writes into its turntable
pty. Nothing is ever sent to the table; the driver reads the lines that are waiting
(:class:`~bacal_turntable.codec.ReadingStream`) at each poll.

A line is one reading in degrees, in either form the display or a person writes it:

* decimal degrees, with a point or a comma: ``45.0034``, ``-44,99889``;
* degrees, minutes, seconds separated by blanks or by ``° ′ ″ ' " :``, the sign on the degrees:
  ``45 00 12.4``, ``-44°59'47.6"`` — minutes an integer below 60, seconds below 60.

The angle must be finite and within ±360°. :func:`format_reading` writes the display's form
(``+45 00 12.4``, seconds to 0.1″), :func:`parse_reading` reads both (also for the runner, which
checks what the operator typed before it sends it).

The operator reads the display twice per position: when the table is set, and when the averaging
ends. The driver publishes ``/bacal/turntable/angle`` (``sensor_msgs/JointState``, the contract)
at its poll rate as for any table — the table does not move between readings, so the last
reading stands for it. A message that carries a line typed since the previous poll has
``velocity[0] = 0`` (the operator saw the display steady); the repeats of the last reading in
between have ``velocity[0] = NaN`` (nothing observed). That difference is all the run logic needs:
with ``second_reading_tolerance_arcsec`` > 0 (stand file) a dwell starts only at an operator
reading, and once its averaging is over it is held until the next operator reading, which
accepts it, or rejects it when it differs from the first by more than the tolerance (docs
DESIGN.md §4.3). Before the first line nothing is published.
"""

import math

from bacal_turntable.codec import Identity, Measurement, ReadingCodec, ReplyError, Status

NAME = 'bacal-display/1'
#: Resolution of the display, arcsec (УМ1-Ц class).
RESOLUTION_ARCSEC = 0.4
#: Longest reading line, bytes.
MAX_LINE = 64
LIMIT_DEG = 360.0
_SEPARATORS = str.maketrans(dict.fromkeys('°′″\'":', ' '))


def parse_reading(text: str) -> float:
    """Return the reading ``text`` (decimal degrees or D M S) in degrees.

    Raises
    ------
    ValueError
        If ``text`` is not a reading within ±360°; the message quotes it and says why.
    """
    fields = text.translate(_SEPARATORS).replace(',', '.').split()
    shown = text.strip()
    if len(fields) not in (1, 3):
        raise ValueError(f'{shown!r} is not a reading: decimal degrees or degrees minutes '
                         'seconds expected')
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise ValueError(f'{shown!r} is not a reading: not a number') from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'{shown!r} is not a reading: not finite')
    if len(values) == 1:
        angle = values[0]
    else:
        degrees, minutes, seconds = values
        if degrees != int(degrees) or minutes != int(minutes) or not 0 <= minutes < 60 \
                or not 0 <= seconds < 60:
            raise ValueError(f'{shown!r} is not a reading: whole degrees, whole minutes below '
                             '60 and seconds below 60 expected')
        sign = -1.0 if fields[0].startswith('-') else 1.0
        angle = sign * (abs(degrees) + minutes / 60.0 + seconds / 3600.0)
    if abs(angle) > LIMIT_DEG:
        raise ValueError(f'{shown!r} is not a reading: beyond ±{LIMIT_DEG:g}°')
    return angle


def format_reading(angle_deg: float) -> bytes:
    """Return the display's line for ``angle_deg``: ``+DDD MM SS.S`` and a newline."""
    tenths = round(abs(angle_deg) * 36000.0)
    degrees, rest = divmod(tenths, 36000)
    minutes, seconds = divmod(rest, 600)
    sign = '-' if angle_deg < 0 and tenths else '+'
    return f'{sign}{degrees} {minutes:02d} {seconds / 10:04.1f}\n'.encode('ascii')


class DisplayCodec(ReadingCodec):
    """Readings typed from the display, one per line (driver side)."""

    name = NAME
    max_line = MAX_LINE
    angle_resolution_deg = RESOLUTION_ARCSEC / 3600.0
    identity = Identity('operator', 'display-only goniometer', 'none', NAME)

    def decode_reading(self, line: bytes) -> Measurement:
        """Parse a typed line: the table still at that reading (velocity 0), a manual table."""
        try:
            angle = parse_reading(line.decode('utf-8'))
        except UnicodeDecodeError:
            raise ReplyError(f'{line!r} is not a reading: not UTF-8 text') from None
        except ValueError as exc:
            raise ReplyError(str(exc)) from None
        return Measurement(angle, 0.0, Status())
