"""
``nnftsmc send``: send a JointTrajectory to the controller, as ``ros2 topic pub`` would.

::

    nnftsmc send -p 0.5,-0.3                         # one point, reached after 2 s
    nnftsmc send -p 0.5,-0.3 -p 0,0 -t 2,4           # two points, at 2 s and 4 s
    nnftsmc send -p 0.5,-0.3 -v 0,0 -a 0,0 -t 3      # quintic (velocities, accelerations)
    nnftsmc send --file points.yaml --wait 0.01      # points from YAML; wait within 0.01 rad

The YAML file has the scenario's ``trajectory:`` form (doc/trajectories.md): ``joint_names``
(optional) and ``points``, each ``positions`` (rad), optional ``velocities`` (rad/s),
``accelerations`` (rad/s^2), and ``time_from_start`` (s).  The points are checked here as the
controller checks them (lengths, NaN / Inf, increasing times; the joint limits are the
controller's) and printed as sent, once the controller reports progress (it refuses a
trajectory before its first joint state).  ``--wait TOL`` then follows ``~/controller_state`` until
the reference holds the last point and every joint's |error| is below TOL rad, and prints the
final error; exit code 1 if that does not happen within ``--timeout`` s.
"""

import argparse
import math
import sys
import time
from typing import List, Optional

import yaml

from .topics import RosSession, signals_raise, split_ros_args, ToolError
from ..arm.joint_trajectory import parse_points, TrajectoryRefused, validate
from ..names import CONTROLLER_STATE_TRAJECTORY_TOPIC, JOINT_NAMES, JOINT_TRAJECTORY_TOPIC

#: s: the time of the first point when ``--times`` is not given, then one more per point.
DEFAULT_STEP = 2.0


def _numbers(text, what):
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise ToolError(f'{what}: expected numbers separated by commas, got {text!r}') \
            from None
    return values


def points_from_args(ns):
    """Return (joint names, points) from the command line."""
    positions = [_numbers(p, '--positions') for p in ns.positions]
    n = len(positions)
    times = (_numbers(ns.times, '--times') if ns.times
             else [DEFAULT_STEP * (i + 1) for i in range(n)])
    if len(times) != n:
        raise ToolError(f'--times: {len(times)} times for {n} points')
    velocities = [_numbers(v, '--velocities') for v in ns.velocities] or [[]] * n
    accelerations = [_numbers(a, '--accelerations') for a in ns.accelerations] or [[]] * n
    for what, rows in (('--velocities', velocities), ('--accelerations', accelerations)):
        if len(rows) != n:
            raise ToolError(f'{what}: given {len(rows)} times for {n} points')
    names = ns.joints.split(',') if ns.joints else list(JOINT_NAMES)
    return names, list(zip(positions, velocities, accelerations, times))


def points_from_file(path, joints=None):
    """Return (joint names, points) from a YAML file of points."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ToolError(f'{path}: {" ".join(str(exc).split())}') from None
    if isinstance(data, dict) and 'trajectory' in data:  # a scenario file
        data = data['trajectory']
    try:
        names, points = parse_points(data, JOINT_NAMES, 'points file')
    except ValueError as exc:
        raise ToolError(f'{path}: {exc}') from None
    return (joints.split(',') if joints else names), points


def build_message(names, points):
    """Return the JointTrajectory (stamp 0: start now) of checked points."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.joint_names = list(names)
    for p, v, a, t in points:
        point = JointTrajectoryPoint()
        point.positions = [float(x) for x in p]
        point.velocities = [float(x) for x in v]
        point.accelerations = [float(x) for x in a]
        ns = int(round(float(t) * 1e9))
        point.time_from_start = Duration(sec=ns // 10**9, nanosec=ns % 10**9)
        msg.points.append(point)
    return msg


def describe(names, points, goal, topic):
    """Return the lines printed for what was sent."""
    lines = [f'sent to {topic}: joints {list(names)}, {len(points)} points ({goal.kind}), '
             'stamp 0 (start now)']
    for i, (p, v, a, t) in enumerate(points):
        extra = (f', velocities {list(v)}' if len(v) else '') + (
            f', accelerations {list(a)}' if len(a) else '')
        lines.append(f'  point {i} at {float(t):.3f} s: positions {list(p)}{extra}')
    return lines


class Progress:
    """Follows ``~/controller_state``: the last error, and whether the last point is held."""

    def __init__(self, names, target):
        """Take the joints and the last point's positions."""
        self.names, self.target = list(names), list(target)
        self.error = None
        self.held = False
        self.messages = 0

    def __call__(self, msg):
        """Take one JointTrajectory of the controller's progress."""
        self.messages += 1
        if len(msg.points) < 3:
            return
        reference, error = msg.points[0], msg.points[2]
        index = {name: i for i, name in enumerate(msg.joint_names)}
        if not all(name in index for name in self.names):
            return
        idx = [index[name] for name in self.names]
        self.error = [error.positions[i] for i in idx]
        self.held = all(abs(reference.positions[i] - q) <= 1e-9
                        and reference.velocities[i] == 0.0
                        for i, q in zip(idx, self.target))

    def within(self, tolerance):
        """Return whether the last point is held and every |error| is below ``tolerance``."""
        return self.held and self.error is not None and all(
            abs(e) < tolerance for e in self.error)


def build_parser():
    """Return the argument parser."""
    from .cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='send', description=__doc__.split('\n\n')[0],
                                     formatter_class=HelpFormatter)
    parser.add_argument('-p', '--positions', action='append', default=[], metavar='Q1,Q2',
                        help='one point (rad, the joints in order); repeat for more points')
    parser.add_argument('-t', '--times', default='', metavar='T1,T2',
                        help='time_from_start of each point, s (default 2, 4, ...)')
    parser.add_argument('-v', '--velocities', action='append', default=[],
                        metavar='V1,V2', help='velocities of each point, rad/s (cubic)')
    parser.add_argument('-a', '--accelerations', action='append', default=[],
                        metavar='A1,A2', help='accelerations of each point, rad/s^2 '
                        '(quintic; needs velocities)')
    parser.add_argument('--file', default=None, metavar='YAML', help='points from a file')
    parser.add_argument('--joints', default='', metavar='J1,J2',
                        help="joint names (default: the file's, else the model's)")
    parser.add_argument('--topic', default=JOINT_TRAJECTORY_TOPIC)
    parser.add_argument('--state-topic', default=CONTROLLER_STATE_TRAJECTORY_TOPIC)
    parser.add_argument('--wait', type=float, default=None, metavar='TOL',
                        help='wait until the last point is held within TOL rad; print the '
                        'error')
    parser.add_argument('--timeout', type=float, default=30.0, metavar='S',
                        help='s to wait for the controller and, with --wait, for the arm')
    return parser


def main(args: Optional[List[str]] = None) -> int:
    """Send the trajectory; return 0, or 1 when --wait does not end within the tolerance."""
    tool_args, ros_args = split_ros_args(args)
    ns = build_parser().parse_args(tool_args)
    if bool(ns.file) == bool(ns.positions):
        raise ToolError('give the points with --positions or with --file (one of them)')
    if ns.wait is not None and not (math.isfinite(ns.wait) and ns.wait > 0.0):
        raise ToolError(f'--wait: a tolerance > 0 rad, got {ns.wait}')
    names, points = (points_from_file(ns.file, ns.joints) if ns.file
                     else points_from_args(ns))
    try:
        goal = validate(names, names, points)
    except TrajectoryRefused as exc:
        raise ToolError(exc.text) from None
    from trajectory_msgs.msg import JointTrajectory
    with signals_raise(), RosSession('send', ros_args) as session:
        node = session.node
        topic = node.resolve_topic_name(ns.topic)
        progress = Progress(names, points[-1][0])
        node.create_subscription(JointTrajectory, ns.state_topic, progress, 10)
        pub = node.create_publisher(JointTrajectory, topic, 10)
        session.spin_for(ns.timeout, until=lambda: pub.get_subscription_count() > 0)
        if pub.get_subscription_count() == 0:
            raise ToolError(f'no controller subscribed to {topic} within {ns.timeout:g} s')
        # The controller refuses a trajectory before its first joint state: wait for it.
        session.spin_for(ns.timeout, until=lambda: progress.messages > 0)
        if not progress.messages:
            print(f'no progress on {ns.state_topic} within {ns.timeout:g} s (no joint states '
                  'yet?): sending anyway', flush=True)
        pub.publish(build_message(names, points))
        print('\n'.join(describe(names, points, goal, topic)), flush=True)
        from rclpy.duration import Duration
        pub.wait_for_all_acked(Duration(seconds=min(5.0, ns.timeout)))
        if ns.wait is None:
            return 0
        end = time.monotonic() + ns.timeout
        session.spin_for(ns.timeout, until=lambda: progress.within(ns.wait))
        error = 'none received' if progress.error is None else ', '.join(
            f'{n} {e:+.3e}' for n, e in zip(names, progress.error))
        if progress.within(ns.wait):
            print(f'within {ns.wait:g} rad: final error (q_d - q) {error} rad')
            return 0
        waited = ns.timeout - max(0.0, end - time.monotonic())
        print(f'NOT within {ns.wait:g} rad after {waited:.1f} s'
              + ('' if progress.held else ' (the last point is not held yet)')
              + f': error (q_d - q) {error} rad')
        return 1


if __name__ == '__main__':
    from .cli import run_tool
    sys.exit(run_tool(main, prog='send'))
