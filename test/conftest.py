"""
Shared test set-up: every test run talks DDS only to itself; every test has a tier.

Tiers (markers registered in setup.cfg): ``unit`` (plain pytest, no rclpy, no processes),
``ros`` (in-process rclpy), ``processes`` (starts executables or other processes),
``network`` (network namespaces).  Each test module sets one with ``pytestmark``; a test may
add a heavier one (``@pytest.mark.processes`` in a unit module).  A test without a tier
fails the collection; a run of the unit tier alone fails if rclpy was imported.

Parallel runs (pytest-xdist, ``-n 2``: ``make test``): each worker talks DDS on a domain id of
its own (the run's id + 1 + the worker's number), so that two workers' graphs never meet; the
rclpy check of the unit tier is made on every worker and reported to the controller.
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


def pytest_configure(config):
    """Compile (or load from the cache) the URDF tick's numba kernels before workers start."""
    if not hasattr(config, 'workerinput'):  # the controller, or a run without xdist
        from nnftsmc_ros.control import kernels
        kernels.warm_up()  # processes started together then find the cache written


def worker_domain_id(run_domain_id, worker):
    """
    Return the ROS domain id of pytest-xdist worker ``worker`` ('gw0', 'gw1', ...).

    The run's id (the controller's, which the workers inherit) + 1 + the worker's number,
    wrapped into the valid ids 0-232: two workers of one run never share a domain.
    """
    return str((int(run_domain_id) + 1 + int(worker[2:])) % 233)


if os.environ.get('PYTEST_XDIST_WORKER'):
    os.environ['ROS_DOMAIN_ID'] = worker_domain_id(os.environ['ROS_DOMAIN_ID'],
                                                   os.environ['PYTEST_XDIST_WORKER'])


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


#: The longest modules on two workers (test time 30-210 s each in the full run of main
#: 780f9a0, 2026-12-24; doc/test_suite.md, "Session 14"), longest first: they run first, so
#: that no worker starts one of them while the other has little left to do.
LONG_MODULES = ('test_readme_commands', 'test_hostile_peer', 'test_agent_training',
                'test_flake8', 'test_tools_ctrl_c', 'test_train_from_bags',
                'test_hostile_bag_files', 'test_tools_param_topic', 'test_tools_bringup',
                'test_rl', 'test_parameter_guard', 'test_demo_online', 'test_fleet_restart',
                'test_train_numerics', 'test_demo_robot', 'test_online_trainer',
                'test_trainer_node', 'test_rl_bc_floor', 'test_trainer_process',
                'test_ros_processes', 'test_demo', 'test_recorder_process',
                'test_send_process', 'test_training_n_joints')


def long_modules_first(items):
    """Return ``items`` with the :data:`LONG_MODULES` first (in its order), the rest after."""
    rank = {name: k for k, name in enumerate(LONG_MODULES)}
    return sorted(items, key=lambda item: rank.get(item.path.stem, len(rank)))


def pytest_collection_modifyitems(session, config, items):
    """Refuse tests without a tier marker; put the long modules first (xdist's schedule)."""
    missing = [item.nodeid for item in items if not tiers_of(item)]
    if missing:
        raise pytest.UsageError(
            'tests without a tier marker (pytestmark = pytest.mark.unit / ros / processes / '
            'network, see setup.cfg): ' + ', '.join(missing[:10])
            + (f' and {len(missing) - 10} more' if len(missing) > 10 else ''))
    items[:] = long_modules_first(items)


def pytest_collection_finish(session):
    """Note whether only unit-tier tests run (after the deselection by -m)."""
    session.unit_tier_only = bool(session.items) and all(tiers_of(item) == {'unit'}
                                                         for item in session.items)


def _unit_tier_imported_rclpy(session):
    """Return True when only unit-tier tests ran here and rclpy was imported."""
    return getattr(session, 'unit_tier_only', False) and 'rclpy' in sys.modules


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """Collect an xdist worker's rclpy check of the unit tier (on the controller)."""
    if getattr(node, 'workeroutput', {}).get('unit_tier_imported_rclpy'):
        node.config.unit_tier_imported_rclpy = True


def pytest_sessionfinish(session, exitstatus):
    """Fail a run of only unit-tier tests that imported rclpy (collection or tests)."""
    workeroutput = getattr(session.config, 'workeroutput', None)
    if workeroutput is not None:  # an xdist worker: the controller decides
        workeroutput['unit_tier_imported_rclpy'] = _unit_tier_imported_rclpy(session)
        return
    if _unit_tier_imported_rclpy(session) or getattr(session.config,
                                                     'unit_tier_imported_rclpy', False):
        sys.stderr.write('\nunit tier: rclpy was imported (a unit test or its imports use '
                         'ROS: mark it ros or processes)\n')
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
