"""
ROS 2 nodes of nnftsmc_ros: thin layers over the core.

Importing this package first turns SIGINT / SIGTERM into stop requests in a node program
(:mod:`nnftsmc_ros.ros.stop`), before any node module loads rclpy, numpy or torch.
"""

from ..ros.stop import defer_stop_signals

defer_stop_signals()
