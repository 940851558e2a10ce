"""In-process tests of the controller node (private rclpy Context, no other process)."""

import math

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS
from nnftsmc_ros.control.simulate import build_law
from nnftsmc_ros.nodes.controller import Controller, STATE_LAYOUT
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_graph_test_utils import Probe, Ros, write_scenario
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros

Q, DQ = (0.1, -0.05), (0.2, 0.4)


def make_controller(ros, **params):
    """Create a controller with parameter overrides (``a__b`` stands for ``a.b``)."""
    overrides = [Parameter(k.replace('__', '.'), value=v) for k, v in params.items()]
    return ros.add(Controller(context=ros.context, parameter_overrides=overrides))


def connect(ros, ctl):
    """Return a probe matched with the controller in both directions."""
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: ctl.state_sub.get_publisher_count() >= 1
                          and ctl.command_pub.get_subscription_count() >= 1
                          and ctl.state_pub.get_subscription_count() >= 1)
    return probe


def expected(law_name, k, q, dq, gains=None, steps=()):
    """Return the core law's torque at tick k after the earlier ticks ``steps``."""
    sc = load_scenario()
    law = build_law(sc, law_name, gains)
    law.reset()
    for kk, qq, dd in list(steps) + [(k, q, dq)]:
        t = kk * sc.dt
        tau = law.compute(t, qq, dd, *sc.reference.sample(t))
    return tau


def test_parameters_and_gains(ros):
    """Law and gains come from the parameters; the defaults are DEFAULT_GAINS."""
    ctl = make_controller(ros, control_law='tsmc', tsmc__kd=120.0)
    assert ctl.law.name == 'tsmc' and ctl.law.gains['kd'] == 120.0
    assert ctl.gains['nnftsmc'] == DEFAULT_GAINS['nnftsmc']
    for law, gains in DEFAULT_GAINS.items():
        for key, value in gains.items():
            if (law, key) != ('tsmc', 'kd'):
                assert ctl.get_parameter(f'{law}.{key}').value == value
    with pytest.raises(ValueError, match='eta'):
        Controller(context=ros.context,
                   parameter_overrides=[Parameter('nnftsmc.eta', value=2.5)])


def test_answers_with_the_core_law(ros):
    """One command, one reference and one diagnostics message per state, = the core law."""
    ctl = make_controller(ros, control_law='rbf_smc')
    probe = connect(ros, ctl)
    probe.state(0, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 1 and len(probe.diag) == 1
                          and len(probe.references) == 1)
    assert tuple(probe.commands[0]) == expected('rbf_smc', 0, Q, DQ)
    q2, dq2 = (0.11, -0.04), (0.19, 0.41)
    probe.state(1, q2, dq2)
    assert ros.spin_until(lambda: len(probe.commands) == 2 and len(probe.diag) == 2)
    assert tuple(probe.commands[1]) == expected('rbf_smc', 1, q2, dq2, steps=[(0, Q, DQ)])
    ref = probe.references[-1]
    assert (ref.header.stamp.sec, ref.header.stamp.nanosec) == (0, 1_000_000)
    qd, dqd, _ = load_scenario().reference.sample(0.001)
    assert tuple(ref.position) == qd and tuple(ref.velocity) == dqd
    diag = probe.diag[-1]
    assert diag.layout.dim[0].label == ','.join(STATE_LAYOUT)
    d = dict(zip(STATE_LAYOUT, diag.data))
    assert d['k'] == 1 and d['t'] == 0.001 and d['compensator_version'] == -1
    assert (d['s1'], d['s2']) == ctl.law.s
    assert d['e1_1'] == q2[0] - qd[0] and d['e2_2'] == dq2[1] - dqd[1]
    assert d['compute_us'] > 0.0


def test_bad_states_rejected(ros):
    """NaN, wrong sizes, wrong names and stale stamps never become torque."""
    ctl = make_controller(ros, warn_period=10.0)
    probe = connect(ros, ctl)
    bad = [({'position': (math.nan, 0.0), 'velocity': DQ}, 'rejected_nonfinite'),
           ({'position': Q, 'velocity': (0.0, math.inf)}, 'rejected_nonfinite'),
           ({'position': (0.0, 0.0, 0.0), 'velocity': (0.0, 0.0, 0.0),
             'names': ('joint1', 'joint2', 'joint3')}, 'rejected_size'),
           ({'position': (0.0,), 'velocity': DQ}, 'rejected_size'),
           ({'position': Q, 'velocity': DQ, 'names': ('shoulder', 'elbow')}, 'rejected_names'),
           ({'position': Q, 'velocity': DQ, 'names': ()}, 'rejected_names')]
    for kwargs, counter in bad:
        before = ctl.counters[counter]
        probe.state(3, **kwargs)
        assert ros.spin_until(lambda: ctl.counters[counter] == before + 1)
    assert probe.commands == [] and ctl.counters['commands'] == 0
    probe.state(5, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 1)
    probe.state(4, Q, DQ)  # older than the last answered one
    assert ros.spin_until(lambda: ctl.counters['rejected_stale'] == 1)
    probe.state(5, Q, DQ)  # the same again (a lockstep republish): the same command again
    assert ros.spin_until(lambda: len(probe.commands) == 2)
    assert probe.commands[1] == probe.commands[0] and ctl.counters['repeated'] == 1
    # Joints in the other order are put back in order.
    probe.state(6, (Q[1], Q[0]), (DQ[1], DQ[0]), names=('joint2', 'joint1'))
    assert ros.spin_until(lambda: len(probe.commands) == 3)
    assert tuple(probe.commands[2]) == expected('nnftsmc', 6, Q, DQ, steps=[(5, Q, DQ)])


def test_max_state_age_with_sim_time(ros):
    """With use_sim_time, states older than max_state_age by /clock are stale."""
    ctl = make_controller(ros, use_sim_time=True, max_state_age=0.01)
    probe = connect(ros, ctl)
    clock_pub = probe.create_publisher(Clock, '/clock', 10)
    assert ros.spin_until(lambda: clock_pub.get_subscription_count() >= 1)
    msg = Clock()
    msg.clock.sec = 1
    clock_pub.publish(msg)
    assert ros.spin_until(lambda: ctl.get_clock().now().nanoseconds == 1_000_000_000)
    probe.state(100, Q, DQ)  # t = 0.1 s, 0.9 s old
    assert ros.spin_until(lambda: ctl.counters['rejected_stale'] == 1)
    probe.state(995, Q, DQ)  # 5 ms old
    assert ros.spin_until(lambda: len(probe.commands) == 1)


def test_refused_parameter_changes_leave_the_law(ros):
    """Bad values are refused with a reason; the running law object and gains stay."""
    ctl = make_controller(ros)
    law, gains = ctl.law, dict(ctl.law.gains)
    for name, value, reason in (('nnftsmc.eta', 2.5, 'eta'), ('nnftsmc.kd', -1.0, 'kd'),
                                ('nnftsmc.alpha', math.nan, 'finite'),
                                ('control_law', 'pid', 'control_law'),
                                ('max_state_age', -1.0, 'max_state_age'),
                                ('checkpoint', '/nonexistent.npz', 'checkpoint')):
        result = ctl.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and reason in result.reason
        assert ctl.law is law and ctl.law.gains == gains
    # A wrong type is refused by rclpy (the parameter is statically typed).
    assert not ctl.set_parameters([Parameter('nnftsmc.kd', value='high')])[0].successful
    # Atomic: one bad value refuses the good one with it.
    result = ctl.set_parameters_atomically([Parameter('nnftsmc.kd', value=100.0),
                                            Parameter('nnftsmc.eta', value=3.0)])
    assert not result.successful and ctl.law.gains['kd'] == 160.0
    assert ctl.get_parameter('nnftsmc.kd').value == 160.0
    # Good values are taken between two ticks.
    assert ctl.set_parameters([Parameter('nnftsmc.kd', value=100.0)])[0].successful
    assert ctl.law is law and ctl.law.gains['kd'] == 100.0
    assert ctl.set_parameters([Parameter('control_law', value='rbf_smc')])[0].successful
    assert ctl.law.name == 'rbf_smc' and ctl.law_name == 'rbf_smc'
    rbf = ctl.law
    assert not ctl.set_parameters([Parameter('rbf_smc.nodes', value=0)])[0].successful
    assert ctl.law is rbf
    assert ctl.set_parameters([Parameter('rbf_smc.nodes', value=9)])[0].successful
    assert ctl.law.W.shape == (9, 2)


class ConstantCompensator:
    """A stand-in compensator: a constant a, counts its resets."""

    def __init__(self, a):
        """Store a (N m)."""
        self.a = np.array(a, dtype=float)
        self.resets = 0

    def reset(self):
        """Count the reset."""
        self.resets += 1

    def __call__(self, signals):
        """Return the constant compensation."""
        return self.a


def test_compensator_swap(ros):
    """ddpg_nnftsmc: a = 0 without a compensator; set_compensator swaps it between ticks."""
    ctl = make_controller(ros, control_law='ddpg_nnftsmc')
    probe = connect(ros, ctl)
    probe.state(0, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 1)
    base0 = expected('ddpg_nnftsmc', 0, Q, DQ)
    assert tuple(probe.commands[0]) == base0
    comp = ConstantCompensator([0.5, -0.25])
    ctl.set_compensator(comp, version=7)
    assert ctl.law.compensator is None  # not before the next tick
    probe.state(1, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 2 and len(probe.diag) == 2)
    base1 = expected('ddpg_nnftsmc', 1, Q, DQ, steps=[(0, Q, DQ)])
    assert probe.commands[1] == [base1[0] + 0.5, base1[1] - 0.25]
    d = dict(zip(STATE_LAYOUT, probe.diag[-1].data))
    assert (d['a1'], d['a2'], d['compensator_version']) == (0.5, -0.25, 7.0)
    # A new episode (tick 0) resets the law and with it the compensator.
    probe.state(0, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 3)
    assert comp.resets == 1 and ctl.counters['episodes'] == 2
    ctl.set_compensator(None)
    probe.state(1, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 4)
    assert tuple(probe.commands[3]) == base1


def test_reset_service(ros):
    """~/reset forgets the adaptive state: the next answer equals a fresh law's."""
    ctl = make_controller(ros, control_law='rbf_smc')
    probe = connect(ros, ctl)
    for k in range(1, 4):  # one at a time: the loop topics keep only the last message
        probe.state(k, Q, DQ)
        assert ros.spin_until(lambda: len(probe.commands) == k)
    assert np.abs(ctl.law.W).sum() > 0.0
    client = probe.create_client(Trigger, '/controller/reset')
    assert client.wait_for_service(timeout_sec=2.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done) and future.result().success
    assert np.abs(ctl.law.W).sum() == 0.0
    probe.state(4, Q, DQ)
    assert ros.spin_until(lambda: len(probe.commands) == 4)
    assert tuple(probe.commands[3]) == expected('rbf_smc', 4, Q, DQ)


def test_params_file(tmp_path):
    """config/arm_sim.yaml and config/controller.yaml load through --params-file."""
    from nnftsmc_ros.nodes.arm_sim import ArmSim
    import os
    import yaml
    root = os.path.join(os.path.dirname(__file__), '..', 'config')
    files = [os.path.join(root, 'arm_sim.yaml'), os.path.join(root, 'controller.yaml')]
    short = write_scenario(tmp_path / 's.yaml', 0.1)
    args = ['--ros-args', '--params-file', files[0], '--params-file', files[1],
            '-p', f'arm_sim:scenario_file:={short}']
    harness = Ros(args=args)
    try:
        sim = harness.add(ArmSim(context=harness.context))
        ctl = harness.add(Controller(context=harness.context))
        for node, path in zip((sim, ctl), files):
            with open(path, 'r', encoding='utf-8') as f:
                params = yaml.safe_load(f)[node.get_name()]['ros__parameters']
            flat = {}
            for key, value in params.items():
                if isinstance(value, dict):
                    flat.update({f'{key}.{k}': v for k, v in value.items()})
                else:
                    flat[key] = value
            for key, value in flat.items():
                assert node.has_parameter(key), key
                if key != 'scenario_file':
                    assert node.get_parameter(key).value == value, key
        assert sim.steps == 100
        assert ctl.gains == DEFAULT_GAINS
    finally:
        harness.close()


def test_learn_online_sends_transitions(ros, tmp_path):
    """
    learn_online wires ros/live_link.py: transitions go out; it needs a checkpoint.

    No state is answered before the authenticated weights of the trainer arrive.
    """
    import os
    from nnftsmc_ros.learning.compensator import load_checkpoint
    from nnftsmc_ros.learning.weights_auth import generate_key, load_key
    from nnftsmc_ros.names import WEIGHTS_TOPIC
    from nnftsmc_ros.ros.messages import weights_to_msg
    from nnftsmc_ros.ros.qos import latched_qos
    from std_msgs.msg import Float64MultiArray
    with pytest.raises(ValueError, match='checkpoint'):
        Controller(context=ros.context,
                   parameter_overrides=[Parameter('learn_online', value=True)])
    ckpt = os.path.join(os.path.dirname(__file__), '..', 'checkpoints', 'ddpg_compensator.npz')
    if not os.path.isfile(ckpt):
        pytest.skip('no shipped checkpoint')
    key_file = generate_key(str(tmp_path / 'weights.key'))
    ctl = make_controller(ros, control_law='ddpg_nnftsmc', checkpoint=os.path.abspath(ckpt),
                          learn_online=True, transitions_every=3, exploration_sigma=0.0,
                          weights_key_file=key_file)
    assert ctl.command_pub is None  # no command publisher: arm_sim's start gate holds
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: ctl.state_sub.get_publisher_count() >= 1)
    probe.state(0, Q, DQ)
    assert ros.spin_until(lambda: ctl.counters['waiting_weights'] >= 1)
    ros.spin_for(0.2)
    assert not probe.commands and not ctl.link.ready()
    weights_pub = probe.create_publisher(Float64MultiArray, WEIGHTS_TOPIC, latched_qos())
    weights_pub.publish(weights_to_msg(load_checkpoint(ckpt)[0], key=load_key(key_file),
                                       epoch=1))
    assert ros.spin_until(ctl.link.ready)
    connect(ros, ctl)
    batches = []
    probe.create_subscription(Float64MultiArray, '/ddpg/transitions', batches.append, 10)
    for k in range(6):
        probe.state(k, Q, DQ)
        assert ros.spin_until(lambda: len(probe.commands) == k + 1)
    assert ros.spin_until(lambda: len(batches) >= 1)
    d = dict(zip(STATE_LAYOUT, probe.diag[-1].data))
    assert d['compensator_version'] == ctl.link.version >= 0
