"""The Python class of a ROS interface type named as the graph and recordings name it."""

import importlib
from typing import Any

#: Interface kinds whose generated module holds message classes (``srv`` and ``action`` for
#: the messages of services and actions, such as service event topics).
KINDS = ('msg', 'srv', 'action')


def message_class(type_name: str) -> Any:
    """Return the message class of ``pkg/msg/Type`` (or ``pkg/srv/...``, ``pkg/action/...``).

    Raises
    ------
    ValueError
        When ``type_name`` is not of that form or the type is not installed here, naming it.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] not in KINDS or not parts[0] or not parts[2]:
        raise ValueError(f'type {type_name!r} is not pkg/msg/Type')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f'type {type_name!r} is not installed here') from None
