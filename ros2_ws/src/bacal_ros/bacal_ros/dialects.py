"""Dialect registry of the device drivers: protocol name → codec class, imported on first use.

Pure (no rclpy): the drivers' codec modules each keep one `DialectRegistry`, whose ``known``
table is the one line a new dialect adds; `get` imports the module of a known dialect the first
time it is asked for, so a driver loads only the protocol it speaks.
"""

import importlib
from typing import Callable, Generic, TypeVar

C = TypeVar('C')


class DialectRegistry(Generic[C]):
    """
    Codec classes by dialect name.

    Parameters
    ----------
    device : str
        What the dialects talk to, for messages ('turntable', 'accelerometer').
    known : dict
        Dialect name → ``module:class`` of its codec.
    error : type of Exception
        Raised for an unknown dialect or a codec class that cannot be registered.
    check : callable, optional
        Further check of a codec class; raises ``error`` naming what is wrong.
    """

    def __init__(self, device: str, known: dict[str, str], error: type[Exception],
                 check: Callable[[type[C]], None] | None = None) -> None:
        self.device = device
        self.known = known
        self.error = error
        self.check = check
        self.registered: dict[str, type[C]] = {}

    def register(self, codec_class: type[C]) -> type[C]:
        """Register a codec class under its ``name`` (usable as a class decorator)."""
        name = getattr(codec_class, 'name', '')
        if not name:
            raise self.error(f'codec_class {codec_class.__name__} has no name')
        if self.check is not None:
            self.check(codec_class)
        self.registered[name] = codec_class
        return codec_class

    def names(self) -> list[str]:
        """Return the names of every known or registered dialect, sorted."""
        return sorted(set(self.known) | set(self.registered))

    def get(self, name: str) -> C:
        """
        Return a codec instance of the dialect ``name``.

        Raises
        ------
        Exception
            Of the registry's ``error`` type, when no dialect of that name is known; the
            message lists the known ones.
        """
        if name not in self.registered and name in self.known:
            module_name, class_name = self.known[name].split(':')
            self.register(getattr(importlib.import_module(module_name), class_name))
        if name not in self.registered:
            raise self.error(f'protocol {name!r} is not a known {self.device} dialect '
                             f'(known: {", ".join(self.names())})')
        return self.registered[name]()
