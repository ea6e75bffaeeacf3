"""ROS 2 parameters declared from `bacal_core.spec.ParameterSpec` tables.

Every node keeps its parameters as one tuple of specs (name, type, default, description, unit,
range, read-only); `declare` gives each a ``ParameterDescriptor`` built from its spec, so
``ros2 param describe`` shows the same text, unit and range as the docs, and the values are
checked by the same `ParameterSpec.check` the pure tools use.
"""

import array
from typing import Any, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from bacal_core.spec import ParameterError, ParameterSpec

ROS_TYPES = {'double': ParameterType.PARAMETER_DOUBLE,
             'integer': ParameterType.PARAMETER_INTEGER,
             'bool': ParameterType.PARAMETER_BOOL,
             'string': ParameterType.PARAMETER_STRING,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'string_array': ParameterType.PARAMETER_STRING_ARRAY}
UNSET_TYPES = {'double': Parameter.Type.DOUBLE, 'integer': Parameter.Type.INTEGER,
               'bool': Parameter.Type.BOOL, 'string': Parameter.Type.STRING,
               'double_array': Parameter.Type.DOUBLE_ARRAY,
               'string_array': Parameter.Type.STRING_ARRAY}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of ``spec`` (description, unit, range, read-only)."""
    constraints = []
    if spec.unit:
        constraints.append(f'unit: {spec.unit}')
    if spec.choices:
        constraints.append(f'one of: {", ".join(spec.choices)}')
    if spec.length:
        constraints.append(f'{spec.length} values')
    if spec.low is not None and spec.high is not None and spec.kind == 'double_array':
        constraints.append(f'each in [{spec.low:g}, {spec.high:g}]')
    desc = ParameterDescriptor(type=ROS_TYPES[spec.kind], description=spec.description,
                               additional_constraints='; '.join(constraints),
                               read_only=spec.read_only)
    if spec.kind == 'double' and spec.low is not None and spec.high is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                        to_value=float(spec.high), step=0.0)]
    if spec.kind == 'integer' and spec.low is not None and spec.high is not None:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


def ros_value(value: Any) -> Any:
    """Return a ROS parameter value with arrays (``array('d')``, tuples) as lists."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def declare(node: Node, specs: Iterable[ParameterSpec], check: bool = True) -> dict[str, Any]:
    """
    Declare every parameter of ``specs`` on ``node`` and return their values by name.

    A spec without a default is declared uninitialised (its value is None until set).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the parameters.
    specs : iterable of ParameterSpec
        The node's parameter table.
    check : bool
        Check each value with `ParameterSpec.check` and refuse a required one left unset (the
        estimator checks its values as a whole, through ``StandConfig``, instead).

    Raises
    ------
    bacal_core.spec.ParameterError
        With ``check``: naming the parameter, its value and what is valid.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        initial = UNSET_TYPES[spec.kind] if spec.default is None else spec.default
        node.declare_parameter(spec.name, initial, descriptor(spec))
        try:
            value = ros_value(node.get_parameter(spec.name).value)
        except ParameterUninitializedException:
            value = None
        if check:
            if value is None:
                if spec.required:
                    raise ParameterError(f'{spec.name} is required ({spec.description})')
            else:
                value = spec.check(value)
        values[spec.name] = value
    return values
