"""
The composed lockstep tick's shortcuts give what the general paths give (doc/n_joints_ros.md).

- the router's direct path (a stream topic's message object from the spin thread) delivers
  as the general path does: the object itself, KEEP_LAST depth, sequence numbers, message
  info (the general path is forced by a raw subscription on the same topic);
- ``ArmSimCore._checked`` clamps a URDF arm's command once: the torque it returns is
  ``validate``'s, the applied one ``_clamp``'s, and ``clamped`` counts the commands beyond
  the limit exactly as the check by ``abs`` did;
- the controller's one-pass torque check keeps its verdicts, an infinite ``fault_torque``
  included.
"""

from dataclasses import replace
import math
import operator
import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore, PUBLISH
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.control.step import COMMAND, ControllerStep, SAFE
from nnftsmc_ros.ros.intra_process import IntraProcess
from nnftsmc_ros.ros.qos import stream_qos
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.serialization import serialize_message
from ros_graph_test_utils import Ros
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros  # the router's test needs rclpy (the module imports it)

PANDA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                     'scenarios', 'panda_default.yaml')


def _deliveries(raw_too):
    """Publish 3 messages, drain, 2 more, drain; return what the depth-2 subscription got."""
    ros = Ros()
    router = IntraProcess().install()
    try:
        node = ros.add(Node('direct_path', context=ros.context))
        router.add_node(node)
        pub = node.create_publisher(Float64MultiArray, '/direct_path_test', stream_qos(2))
        got, raw = [], []
        node.create_subscription(Float64MultiArray, '/direct_path_test',
                                 lambda m, info: got.append((m, info)), stream_qos(2))
        if raw_too:
            node.create_subscription(Float64MultiArray, '/direct_path_test', raw.append,
                                     stream_qos(2), raw=True)
        assert router._routes_of(pub) and (pub in router._direct) is not raw_too
        msgs = [Float64MultiArray(data=[float(i), -float(i)]) for i in range(5)]
        for msg in msgs[:3]:
            pub.publish(msg)
        router.drain()
        for msg in msgs[3:]:
            pub.publish(msg)
        router.drain()
        if raw_too:
            assert raw == [serialize_message(m) for m in msgs[1:]]
        return msgs, got, dict(router.counters)
    finally:
        router.uninstall()
        ros.close()


def test_direct_path_delivers_as_the_general_path():
    """Same objects, depth drops, sequence numbers and info fields with and without it."""
    for raw_too in (False, True):
        msgs, got, counters = _deliveries(raw_too)
        assert [m for m, _ in got] == msgs[1:]  # depth 2: the first of three dropped
        assert all(m is sent for (m, _), sent in zip(got, msgs[1:]))  # zero copy
        assert [info['publication_sequence_number'] for _, info in got] == [2, 3, 4, 5]
        assert all(info['source_timestamp'] <= info['received_timestamp'] for _, info in got)
        assert counters['dropped_depth'] == (2 if raw_too else 1)  # the raw one drops too
        assert counters['delivered'] == (8 if raw_too else 4)


def test_checked_clamps_once_as_validate_and_clamp():
    """(tau, applied) = (validate, _clamp); 'clamped' counts |tau| > limit on some joint."""
    core = ArmSimCore(replace(load_scenario(PANDA), duration=0.5), 'lockstep')
    assert core.start(0.0) == PUBLISH
    limit = tuple(float(v) for v in core.plant.torque_limit)
    rng = np.random.default_rng(3)
    cases = [tuple((rng.uniform(-1.5, 1.5, core.n) * limit).tolist()) for _ in range(100)]
    cases += [limit, tuple(-v for v in limit), (0.0,) * core.n, (-0.0,) * core.n]
    beyond = 0
    for tau in cases:
        beyond += any(map(operator.gt, map(abs, tau), limit))
        before = core.counters['clamped']
        checked = core._checked(list(tau), 0.0)
        assert checked == (tau, core._clamp(tau))
        assert core.validate(list(tau)) == tau
        assert core.counters['clamped'] - before == 2 * (core._clamp(tau) != tau)
    assert core.counters['clamped'] == 2 * beyond and 0 < beyond < len(cases)
    for tau in cases[:20]:  # the lockstep step applies the clamped torque
        k = core.k
        core.published(0.0)
        assert core.command(list(tau), 0.0) == PUBLISH
        assert core.applied == core._clamp(tau)
        assert core.record.rows[k, 1 + 2 * core.n:].tolist() == list(core._clamp(tau))


class _Fixed:
    """A stand-in law giving a chosen torque."""

    name = 'nnftsmc'
    s = (0.0, 0.0)
    n = 2

    def __init__(self, tau):
        self.tau = tau

    def reset(self):
        pass

    def compute(self, t, q, dq, qd, dqd, ddqd):
        return self.tau


@pytest.mark.parametrize('fault_torque, tau, kind, counter', [
    (1e4, (1e4, -1e4), COMMAND, None),  # at the bound: not beyond it
    (1e4, (1e4, math.nextafter(-1e4, -math.inf)), SAFE, 'torque_out_of_bounds'),
    (math.inf, (1e300, -1e300), COMMAND, None),
    (math.inf, (math.inf, 0.0), SAFE, 'nonfinite_torque'),
    (math.inf, (0.0, math.nan), SAFE, 'nonfinite_torque'),
    (1.0, (math.nan, 2.0), SAFE, 'nonfinite_torque')])
def test_one_pass_torque_check_keeps_the_verdicts(fault_torque, tau, kind, counter):
    """A torque at the bound passes, beyond it or not finite latches the same fault as before."""
    gains = {law: validate_gains(law) for law in DEFAULT_GAINS}
    step = ControllerStep(load_scenario(), 'nnftsmc', gains, fault_torque=fault_torque)
    step.law = _Fixed(tau)
    ans = step.step(('joint1', 'joint2'), (0.0, 0.0), (0.0, 0.0), 0)
    assert ans.kind == kind
    if counter is None:
        assert ans.tau == tau and step.fault is None
    else:
        assert step.counters[counter] == 1 and step.fault.startswith(counter)
