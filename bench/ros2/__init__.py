"""The live ROS 2 node driven from outside: ``harness`` starts ``hoe-ros2`` in its own process and a client node
that feeds it and records its outputs (used by bench.ros2_latency and by the live-node tests)."""
