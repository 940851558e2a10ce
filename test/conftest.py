"""
Shared test set-up: every test run talks DDS only to itself; every test has a tier.

Tiers (markers registered in setup.cfg): ``unit`` (plain pytest, no rclpy, no processes),
``ros`` (in-process rclpy), ``processes`` (starts executables or other processes),
``network`` (network namespaces).  Each test module sets one with ``pytestmark``; a test may
add a heavier one (``@pytest.mark.processes`` in a unit module).  A test without a tier
fails the collection; a run of the unit tier alone fails if rclpy was imported.
"""

import os
import sys

import pytest

#: The tier markers, lightest first.
TIERS = ('unit', 'ros', 'processes', 'network')

# A private DDS world per test run (see ../shared/notes/ros_on_pypi.md): localhost only, and
# a domain id of its own unless the caller (make test) already chose one.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')
# One OpenMP thread per torch process unless the caller says otherwise: on the shared 2-core
# machine a default-sized pool made one DDPG unit test 11x slower (206 s against 18 s wall).
os.environ.setdefault('OMP_NUM_THREADS', '1')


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


def tiers_of(item):
    """Return the tier markers of a test item (its own and its module's)."""
    return {mark.name for mark in item.iter_markers() if mark.name in TIERS}


def pytest_collection_modifyitems(session, config, items):
    """Refuse tests without a tier marker (every collected test, selected or not)."""
    missing = [item.nodeid for item in items if not tiers_of(item)]
    if missing:
        raise pytest.UsageError(
            'tests without a tier marker (pytestmark = pytest.mark.unit / ros / processes / '
            'network, see setup.cfg): ' + ', '.join(missing[:10])
            + (f' and {len(missing) - 10} more' if len(missing) > 10 else ''))


def pytest_collection_finish(session):
    """Note whether only unit-tier tests run (after the deselection by -m)."""
    session.unit_tier_only = bool(session.items) and all(tiers_of(item) == {'unit'}
                                                         for item in session.items)


def pytest_sessionfinish(session, exitstatus):
    """Fail a run of only unit-tier tests that imported rclpy (collection or tests)."""
    if getattr(session, 'unit_tier_only', False) and 'rclpy' in sys.modules:
        sys.stderr.write('\nunit tier: rclpy was imported (a unit test or its imports use '
                         'ROS: mark it ros or processes)\n')
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
