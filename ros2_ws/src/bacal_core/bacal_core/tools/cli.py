"""The argument parser of every command: a usage error is one line on stderr and status 2.

``argparse`` prints the whole usage block before its error; the contract (docs/interface.md §6)
wants one line that says what is wrong, so `ArgumentParser` prints ``<prog>: error: <what>
(see <prog> --help)`` alone. `finite_float` is the ``type`` of a float option: ``nan`` and
``inf`` are refused by name, as every other bad number is.
"""

import argparse
import math
import sys
from typing import NoReturn

#: Exit status of a command-line usage error (argparse's).
USAGE_EXIT = 2


class ArgumentParser(argparse.ArgumentParser):
    """`argparse.ArgumentParser` whose usage errors are one stderr line and status 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``<prog>: error: <message> (see <prog> --help)`` and exit with status 2."""
        sys.stderr.write(f'{self.prog}: error: {message} (see {self.prog} --help)\n')
        sys.exit(USAGE_EXIT)


def finite_float(text: str) -> float:
    """Return ``text`` as a finite float; `argparse.ArgumentTypeError` naming it otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text!r} is not a finite number')
    return value
