"""Parameter specifications: one table row per parameter, usable with and without ROS.

A node declares its ROS 2 parameters from a tuple of `ParameterSpec` (``bacal_ros.params``
turns each into a ``ParameterDescriptor`` with description, unit, range and read-only flag);
the pure tools check the same values with `ParameterSpec.check`. Types follow ROS 2 parameter
typing: a ``double`` must be written as a float (``45.0``, not ``45``), as rclpy would refuse
the integer.
"""

from dataclasses import dataclass
import math
from typing import Any

from bacal_core.files.yamlio import brief

TYPES = ('double', 'integer', 'bool', 'string', 'double_array', 'string_array')


class ParameterError(ValueError):
    """A parameter value that cannot be used; the message names the parameter and the value."""


@dataclass(frozen=True)
class ParameterSpec:
    """
    One node or tool parameter: type, default, meaning, unit and valid values.

    Attributes
    ----------
    name : str
        Parameter name.
    kind : str
        One of ``TYPES``.
    default : Any
        Value when the file does not give one; None: no default (see ``required``).
    description : str
        Meaning, with the unit.
    unit : str
        Unit ('' when dimensionless or not a quantity).
    low, high : float or None
        Inclusive range (for arrays: of every element).
    choices : tuple of str
        Allowed strings (empty: any).
    read_only : bool
        False only for what may change during a run.
    length : int or None
        Required length of a ``double_array``.
    required : bool
        With no default: True when always required, False when only some settings need it.
    group : str
        What the value configures, for tables that build several things from one file (the
        estimator's: ``stand``, ``run``, ``options``, ``priors``, ``node``); '' when ungrouped.
    """

    name: str
    kind: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True
    length: int | None = None
    required: bool = True
    group: str = ''

    def check(self, value: Any) -> Any:
        """Return ``value`` if it is valid for this parameter, else raise `ParameterError`."""
        name = self.name
        if self.kind == 'double':
            if isinstance(value, bool) or not isinstance(value, float):
                raise ParameterError(f'{name} must be a float ({self.unit}), got {brief(value)}'
                                     + (f' (write {value}.0)' if isinstance(value, int)
                                        and not isinstance(value, bool) else ''))
            self._range(value)
            return value
        if self.kind == 'integer':
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f'{name} must be an integer, got {brief(value)}')
            self._range(value)
            return value
        if self.kind == 'bool':
            if not isinstance(value, bool):
                raise ParameterError(f'{name} must be true or false, got {brief(value)}')
            return value
        if self.kind == 'string':
            if not isinstance(value, str):
                raise ParameterError(f'{name} must be a string, got {brief(value)}')
            if self.choices and value not in self.choices:
                raise ParameterError(f'{name} must be one of {", ".join(self.choices)}, '
                                     f'got {brief(value)}')
            return value
        if self.kind == 'string_array':
            if not isinstance(value, (list, tuple)) or any(not isinstance(v, str) for v in value):
                raise ParameterError(f'{name} must be a list of strings, got {brief(value)}')
            return [str(v) for v in value]
        if not isinstance(value, (list, tuple)) or any(
                isinstance(v, bool) or not isinstance(v, float) for v in value):
            raise ParameterError(f'{name} must be a list of floats ({self.unit}), got '
                                 f'{brief(value)}')
        if self.length is not None and len(value) != self.length:
            raise ParameterError(f'{name} must hold {self.length} values, got {len(value)}: '
                                 f'{brief(list(value))}')
        for v in value:
            self._range(v)
        return [float(v) for v in value]

    def _range(self, value: float) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f'{self.name} must be finite, got {value!r}')
        if (self.low is not None and value < self.low) or \
                (self.high is not None and value > self.high):
            low = '-inf' if self.low is None else f'{self.low:g}'
            high = 'inf' if self.high is None else f'{self.high:g}'
            raise ParameterError(f'{self.name}={brief(value)} is outside [{low}, {high}] '
                                 f'{self.unit}'.rstrip())
