"""The bacal test plugin for ``./bacal test`` (the package tests register it themselves).

Fixtures and hooks live in ``bacal_ros.testing``, so ``colcon test`` needs nothing outside the
packages; this file makes them available to the system tests in ``tests/`` too.
"""

pytest_plugins = ['bacal_ros.testing']
