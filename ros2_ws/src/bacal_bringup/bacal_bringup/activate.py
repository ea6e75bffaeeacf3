"""``ros2 run bacal_bringup activate``: the drivers go active once the data has its listeners.

The launch files' step of the graph's activation order (``bacal_bringup.activation``, the same
code ``./bacal run`` and ``./bacal demo`` run in-process): waits for both drivers' lifecycle
services, configures them, waits until the recorder and the estimator subscribe to the data
topics, activates them and exits. Exit status 0 once both drivers are active, 1 with one line
naming the driver, topic or transition that failed, 130 on SIGINT or SIGTERM.
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.utilities import remove_ros_args

from bacal_bringup.activation import activate_drivers, ActivationError
from bacal_bringup.graph import ACTIVATION_TIMEOUT_S, DATA_LISTENERS, DRIVER_NODES
from bacal_ros import main as ros_main

EXIT_FAILED, EXIT_INTERRUPTED = 1, 130


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='activate', description=__doc__.splitlines()[0])
    parser.add_argument('--timeout', type=float, default=ACTIVATION_TIMEOUT_S, metavar='S',
                        help='wall seconds for each step (nodes up, subscriptions, '
                             f'transitions; default {ACTIVATION_TIMEOUT_S:g})')
    args = parser.parse_args(argv)
    if not args.timeout > 0:
        parser.error(f'--timeout must be > 0, got {args.timeout:g}')
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else ['activate', *argv]
    args = parse_args(remove_ros_args(argv)[1:])
    stop = ros_main.init(argv)
    node = rclpy.create_node('bacal_activate')
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin(seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while not stop:
            executor.spin_once(timeout_sec=max(0.0, min(ros_main.SPIN_TIMEOUT_S,
                                                        deadline - time.monotonic())))
            if time.monotonic() >= deadline:
                return
        raise KeyboardInterrupt

    try:
        activate_drivers(node, spin, DRIVER_NODES, args.timeout, DATA_LISTENERS,
                         on_active=lambda name: print(f'activate: /{name} active', flush=True))
        return 0
    except ActivationError as exc:
        print(f'activate: {exc}', file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
