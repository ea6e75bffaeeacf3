"""`declare`: ROS parameters from spec tables, with their descriptors and checked values."""

import array
from typing import Any, Iterator

import pytest
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from bacal_core.spec import ParameterError, ParameterSpec
from bacal_ros.params import declare, descriptor, ros_value

pytestmark = pytest.mark.ros

SPECS = (
    ParameterSpec('rate_hz', 'double', 10.0, 'publication rate', unit='Hz', low=0.5,
                  high=50.0),
    ParameterSpec('retries', 'integer', 3, 'attempts before giving up', low=1, high=9),
    ParameterSpec('port', 'string', None, 'serial port of the device'),
    ParameterSpec('parity', 'string', 'none', 'serial parity', choices=('none', 'even'),
                  read_only=False),
    ParameterSpec('level_arcsec', 'double_array', [0.0, 0.0], 'level readings',
                  unit='arcsec', low=-3600.0, high=3600.0, length=2),
)


@pytest.fixture
def context(ros_domain_id: int) -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    yield ctx
    rclpy.shutdown(context=ctx)


def _declare(context: Context, check: bool = True, **given: Any) -> tuple[Node, dict]:
    node = Node('params_test', context=context,
                parameter_overrides=[Parameter(k, value=v) for k, v in given.items()])
    try:
        return node, declare(node, SPECS, check=check)
    except Exception:
        node.destroy_node()
        raise


def test_descriptors_carry_text_unit_range_and_read_only():
    rate, retries, port, parity, level = (descriptor(s) for s in SPECS)
    assert rate.type == ParameterType.PARAMETER_DOUBLE and rate.read_only
    assert rate.description == 'publication rate' and rate.additional_constraints == 'unit: Hz'
    assert (rate.floating_point_range[0].from_value,
            rate.floating_point_range[0].to_value) == (0.5, 50.0)
    assert (retries.integer_range[0].from_value, retries.integer_range[0].to_value,
            retries.integer_range[0].step) == (1, 9, 1)
    assert port.type == ParameterType.PARAMETER_STRING and not port.floating_point_range
    assert parity.additional_constraints == 'one of: none, even' and not parity.read_only
    assert level.additional_constraints == 'unit: arcsec; 2 values; each in [-3600, 3600]'


def test_declare_returns_the_values_and_describes_them_on_the_node(context):
    node, values = _declare(context, port='/dev/ttyUSB0', level_arcsec=[1.5, -2.0])
    try:
        assert values == {'rate_hz': 10.0, 'retries': 3, 'port': '/dev/ttyUSB0',
                          'parity': 'none', 'level_arcsec': [1.5, -2.0]}
        described = node.describe_parameter('rate_hz')
        assert described.description == 'publication rate'
        assert described.additional_constraints == 'unit: Hz'
        assert described.floating_point_range[0].to_value == 50.0
    finally:
        node.destroy_node()


def test_a_required_parameter_left_unset_is_refused_by_name(context):
    with pytest.raises(ParameterError, match=r'^port is required \(serial port of the device\)$'):
        _declare(context)


def test_without_check_an_unset_parameter_is_none(context):
    node, values = _declare(context, check=False, retries=4)
    node.destroy_node()
    assert values['port'] is None and values['retries'] == 4


@pytest.mark.parametrize('given,error,message', [
    ({'rate_hz': 80.0}, ParameterException, r'Parameter rate_hz out of range'),
    ({'retries': 0}, ParameterException, r'Parameter retries out of range'),
    ({'parity': 'odd'}, ParameterError, r"^parity must be one of none, even, got 'odd'$"),
    ({'level_arcsec': [0.0, 4000.0]}, ParameterError,
     r'^level_arcsec=4000\.0 is outside \[-3600, 3600\] arcsec$'),
    ({'level_arcsec': [0.0]}, ParameterError, r'^level_arcsec must hold 2 values, got 1'),
])
def test_a_value_out_of_range_is_refused_with_a_message_naming_it(context, given, error,
                                                                  message):
    with pytest.raises(error, match=message):
        _declare(context, port='/dev/null', **given)


def test_ros_value_gives_arrays_as_lists():
    assert ros_value(array.array('d', [1.0, 2.0])) == [1.0, 2.0]
    assert ros_value((1.0,)) == [1.0] and ros_value('x') == 'x'
