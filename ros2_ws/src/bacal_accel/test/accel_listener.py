"""An in-process listener on the accelerometer driver's topics, spun in a background thread.

Shared by the driver tests and ``bench/accel.py``, which import it by path
(``sys.path``): pytest's importlib mode puts no test directory on the path by itself.
"""

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu


class Listener:
    """Subscribe to the driver's topics in this process, on the given ROS domain.

    Windows are kept with their receipt time (wall clock, s) for latency measurements.
    """

    def __init__(self, domain_id: int, name: str = 'accel_test_listener') -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.lock = threading.Lock()
        self.imu: list[Imu] = []
        self.received: list[float] = []
        self.raw: list[Vector3Stamped] = []
        self.diag: dict[str, str] = {}
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Imu, '/bacal/accel/specific_force', self._on_imu, qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.node.create_subscription(Vector3Stamped, '/bacal/accel/raw', self._on_raw,
                                      qos_profile_sensor_data)
        self.clock_pub = self.node.create_publisher(Clock, '/clock', 10)
        self.change_state = self.node.create_client(ChangeState, '/accel_driver/change_state')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_imu(self, msg: Imu) -> None:
        now = time.time()
        with self.lock:
            self.imu.append(msg)
            self.received.append(now)

    def _on_raw(self, msg: Vector3Stamped) -> None:
        with self.lock:
            self.raw.append(msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            self.diag = {kv.key: kv.value for kv in msg.status[0].values}

    def diagnostics(self) -> dict[str, str]:
        with self.lock:
            return dict(self.diag)

    def windows(self) -> list[Imu]:
        with self.lock:
            return list(self.imu)

    def snapshot(self) -> tuple[list[tuple[float, float]], dict[str, str]]:
        """Return (stamp, receipt time) of every window so far [s] and the newest diagnostics."""
        with self.lock:
            stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in self.imu]
            return list(zip(stamps, self.received)), dict(self.diag)

    def transition(self, transition_id: int) -> bool:
        """Ask the driver for a lifecycle transition, as a lifecycle manager does."""
        if not self.change_state.wait_for_service(timeout_sec=20.0):
            raise AssertionError('no /accel_driver/change_state service')
        future = self.change_state.call_async(
            ChangeState.Request(transition=Transition(id=transition_id)))
        deadline = time.monotonic() + 10.0
        while not future.done():
            if time.monotonic() > deadline:
                raise AssertionError(f'transition {transition_id} got no answer')
            time.sleep(0.02)
        return future.result().success

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
