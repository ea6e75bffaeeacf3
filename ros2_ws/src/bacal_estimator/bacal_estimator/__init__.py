"""The estimator node and the ros2 run entry points of the tools (replay, report, design)."""
