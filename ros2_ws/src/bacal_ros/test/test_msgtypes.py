"""Tests of message_class: graph type names to classes, and clear errors."""

import pytest
from std_msgs.msg import UInt8
from std_srvs.srv import Trigger

from bacal_ros.msgtypes import message_class


def test_message_class_of_a_message_and_a_service_type():
    assert message_class('std_msgs/msg/UInt8') is UInt8
    assert message_class('std_srvs/srv/Trigger') is Trigger


@pytest.mark.parametrize('type_name,problem', [
    ('nope_msgs/msg/X', 'is not installed here'),
    ('std_msgs/msg/NoSuch', 'is not installed here'),
    ('std_msgs/UInt8', 'is not pkg/msg/Type'),
    ('/msg/UInt8', 'is not pkg/msg/Type'),
    ('std_msgs/idl/UInt8', 'is not pkg/msg/Type'),
])
def test_message_class_names_a_type_it_cannot_give(type_name, problem):
    with pytest.raises(ValueError, match=f"type '{type_name}' {problem}"):
        message_class(type_name)
