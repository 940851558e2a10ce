"""Shared test set-up: every test run talks DDS only to itself, on this machine."""

import os

import pytest

# A private DDS world per test run (see ../shared/notes/ros_on_pypi.md): localhost only, and
# a domain id of its own unless the caller (make test) already chose one.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def ros(request):
    """
    Yield a private rclpy context harness; always shut it down.

    The harness class is the test module's ``ROS_HARNESS`` (default:
    ``ros_graph_test_utils.Ros``, which the test spins by hand); rclpy is imported only by the
    tests that use this fixture.
    """
    harness_class = getattr(request.module, 'ROS_HARNESS', None)
    if harness_class is None:
        from ros_graph_test_utils import Ros as harness_class
    harness = harness_class()
    try:
        yield harness
    finally:
        harness.close()
