"""
Trajectories over processes: lockstep = headless on a trajectory scenario; ``nnftsmc send``.

``nnftsmc send`` runs against arm_sim and the controller as executables.

Each test stops every process it started, also when it fails.
"""

import dataclasses
import os
import subprocess
import sys
import time

from builtin_interfaces.msg import Duration
from nnftsmc_ros.arm.joint_trajectory import JointLimits, TrajectoryFollower
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness.launch import node_command, package_root, ros_environment
from nnftsmc_ros.harness.procs import stop_popens as stop_processes
from nnftsmc_ros.harness.ros_runner import run_ros_episode
import numpy as np
import pytest
from ros_graph_test_utils import Probe, Ros, write_scenario
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

pytestmark = pytest.mark.processes


#: Two quintic points inside a 0.5 s run (rad, rad/s, rad/s^2, s).
POINTS = [{'positions': [0.3, -0.2], 'velocities': [0.5, 0.0], 'accelerations': [0.0, 1.0],
           'time_from_start': 0.2},
          {'positions': [0.1, 0.1], 'velocities': [0.0, 0.0], 'accelerations': [0.0, 0.0],
           'time_from_start': 0.35}]


def test_lockstep_equals_headless_on_a_trajectory_scenario(tmp_path):
    """The JTC-style waypoints of a scenario give the same series over DDS as headless."""
    path = write_scenario(tmp_path / 'traj.yaml', 0.5, trajectory={'points': POINTS})
    with open(path) as f:
        data = yaml.safe_load(f)
    del data['reference']
    with open(path, 'w') as f:
        yaml.safe_dump(data, f)
    ros_ep = run_ros_episode(path, 'tde_nnftsmc', timeout=60.0, workdir=str(tmp_path / 'run'))
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'tde_nnftsmc'))
    assert len(ros_ep.t) == len(ref.t) == 500
    assert ref.qd[-1].tolist() == [0.1, 0.1]  # the last point (at 0.35 s), held
    assert ros_ep.extra['controller_counters']['faults'] == 0
    for name in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        diff = np.max(np.abs(getattr(ros_ep, name) - getattr(ref, name)))
        assert diff <= 1e-9, (name, diff)


def start_nodes(procs, path, log, controller_params, sim_params):
    """Start the controller (tde_nnftsmc) and arm_sim on ``path``, appending to ``procs``."""
    for node, params in (('controller', ['control_law:=tde_nnftsmc'] + controller_params),
                         ('arm_sim', sim_params)):
        argv, env = node_command(node)
        args = ['-p', f'scenario_file:={path}']
        for p in params:
            args += ['-p', p]
        procs.append(subprocess.Popen(argv + ['--ros-args'] + args, env=ros_environment(env),
                                      stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True))


def test_a_trajectory_on_the_topic_in_lockstep_equals_the_headless_follower(tmp_path):
    """
    A trajectory stamped 8 s (sim time) replaces the sines over DDS as headless.

    The controller and arm_sim run as executables in lockstep; the trajectory arrives long
    before its start time (it is sent after the first state; at 1 s of sim time it arrived
    too late in both full runs at load 3-5), so the series is deterministic: the
    controller's q_d and arm_sim's q equal a headless run whose reference is a follower given
    the same trajectory.
    """
    path = write_scenario(tmp_path / 'mid.yaml', 9.0)
    names, points, start = ('joint2', 'joint1'), [((0.3, -0.5), (0.2, 0.0), (0.0, 0.0), 0.3),
                                                  ((0.0, 0.4), (0.0, 0.0), (0.0, 0.0), 0.6)], 8.0
    sim_rec, ctl_rec = str(tmp_path / 'sim.npz'), str(tmp_path / 'ctl.npz')
    log = open(tmp_path / 'nodes.log', 'wb')
    procs, harness = [], Ros()

    def read_log():
        return (tmp_path / 'nodes.log').read_text(errors='replace')
    try:
        probe = harness.add(Probe(harness.context))
        pub = probe.create_publisher(JointTrajectory, '/controller/joint_trajectory', 10)
        start_nodes(procs, path, log, [f'record_file:={ctl_rec}'], [f'record_file:={sim_rec}'])
        assert harness.spin_until(lambda: pub.get_subscription_count() >= 1
                                  and len(probe.states) >= 1, 60.0)
        msg = JointTrajectory()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 8, 0
        msg.joint_names = list(names)
        for p, v, a, t in points:
            msg.points.append(JointTrajectoryPoint(
                positions=list(p), velocities=list(v), accelerations=list(a),
                time_from_start=Duration(sec=0, nanosec=int(round(t * 1e9)))))
        # Published until the controller logs its acceptance: a message sent once, as soon as
        # our writer matched the controller's reader, was lost in a CI run (two test workers)
        # while the reader had not matched our writer yet.  Each copy is the same trajectory,
        # so a copy taken while the first is pending replaces it with itself.
        deadline = time.monotonic() + 60.0
        while 'trajectory accepted' not in read_log() and time.monotonic() < deadline:
            pub.publish(msg)
            harness.spin_until(lambda: 'trajectory accepted' in read_log(), 0.2)
        assert harness.spin_until(lambda: True in probe.done and os.path.exists(ctl_rec),
                                  120.0), read_log()
        accepted = [line for line in read_log().splitlines() if 'trajectory accepted' in line]
        assert accepted and all('from t = 8.000 s' in line for line in accepted), read_log()
        with np.load(sim_rec) as sim, np.load(ctl_rec) as ctl:
            rows, crow = sim['rows'], ctl['rows']
    finally:
        stop_processes(procs)
        log.close()
        harness.close()
    scenario = load_scenario(path)
    follower = TrajectoryFollower(('joint1', 'joint2'), scenario.reference,
                                  JointLimits.uniform(2, 1e3, 1e3), rate=0.0)
    follower.submit(names, points, start, now=0.0)
    headless = dataclasses.replace(scenario, reference=follower)
    ref = run_episode(headless, build_law(headless, 'tde_nnftsmc'))
    assert len(ref.t) == 9000 and follower.counters['started'] == 1
    assert ref.qd[-1].tolist() == [0.4, 0.0]  # the last point (joint2 0, joint1 0.4), held
    assert np.max(np.abs(crow[:9000, 0:2] - ref.qd)) <= 1e-9
    assert np.max(np.abs(crow[:9000, 2:4] - ref.dqd)) <= 1e-9
    assert np.max(np.abs(rows[:9000, 1:3] - ref.q)) <= 1e-9
    assert np.abs(ref.qd[7999:8002] - ref.qd[7998:8001]).max() < 2e-3  # no jump at 8 s


def send(args, timeout=120.0):
    """Run ``nnftsmc send args``; return the CompletedProcess."""
    env = ros_environment({'PYTHONPATH': package_root()})
    return subprocess.run([sys.executable, '-m', 'nnftsmc_ros.tools.cli', 'send'] + args,
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_send_prints_what_it_sent_and_waits_until_the_point_is_held(tmp_path):
    path = write_scenario(tmp_path / 'long.yaml', 300.0)
    points = tmp_path / 'points.yaml'
    points.write_text(yaml.safe_dump({'joint_names': ['joint2', 'joint1'], 'points': [
        {'positions': [-0.2, 0.3], 'velocities': [0.0, 0.0], 'accelerations': [0.0, 0.0],
         'time_from_start': 0.5}]}))
    log = open(tmp_path / 'nodes.log', 'wb')
    procs = []
    try:
        start_nodes(procs, path, log, ['controller_state_every:=10'], [])
        done = send(['-p', '0.4,-0.3', '-t', '0.5', '--wait', '0.01', '--timeout', '90'])
        assert done.returncode == 0, (done.stdout, done.stderr,
                                      (tmp_path / 'nodes.log').read_text())
        out = done.stdout
        assert ("sent to /controller/joint_trajectory: joints ['joint1', 'joint2'], 1 points "
                '(linear), stamp 0 (start now)') in out
        assert 'point 0 at 0.500 s: positions [0.4, -0.3]' in out
        assert 'within 0.01 rad: final error (q_d - q) joint1 ' in out
        done = send(['--file', str(points), '--wait', '0.01', '--timeout', '90'])
        assert done.returncode == 0, (done.stdout, done.stderr)
        assert '(quintic)' in done.stdout and "joints ['joint2', 'joint1']" in done.stdout
        assert 'within 0.01 rad: final error (q_d - q) joint2 ' in done.stdout
        assert all(p.poll() is None for p in procs)
    finally:
        stop_processes(procs)
        log.close()


def test_send_refuses_bad_points_with_one_line():
    for args, text in ((['-p', 'nan,0'], 'refused: point 0 positions holds nan'),
                       (['-p', '0,0', '-p', '1,1', '-t', '2,1'], 'times not increasing'),
                       (['-p', '0,0', '-t', '1,2'], '--times: 2 times for 1 points'),
                       ([], 'give the points with --positions or with --file')):
        done = send(args, timeout=60.0)
        assert done.returncode == 1 and text in done.stderr, (args, done.stderr)
        assert 'Traceback' not in done.stderr and done.stderr.count('\n') == 1
    assert os.environ.get('ROS_DOMAIN_ID')  # a private DDS world (conftest / the caller)
