"""
The poisoning probe of issue 24 case 1: a peer on the domain feeds the trainer poisoned rows.

::

    python -m nnftsmc_ros.harness.poison_probe --seconds 60                 # no key: refused
    python -m nnftsmc_ros.harness.poison_probe --seconds 60 --signed --guard bc
    python -m nnftsmc_ros.harness.poison_probe --seconds 60 --signed --guard closed_loop
    python -m nnftsmc_ros.harness.poison_probe --seconds 60 --signed --scenario panda_default

It starts a trainer process (from the shipped checkpoint, with a fresh key file, the node's
defaults otherwise) and, once its first weights are out, publishes real-looking transition
rows on ``/ddpg/transitions`` at ``--rate`` Hz in batches of ``--rows``: the rows of a
headless episode of the shipped actor (default scenario) whose u* columns are the shipped
actor's action plus an offset rising linearly from 0.3 to 1.2 (normalised, clipped to
[-1, 1]) over the run.  Without ``--signed`` the attacker has no key: its batches go
unsigned, every fourth one signed with a wrong key, and one batch of 5 genuine rows, signed
with the real key, is sent twice (the copy is a replay).  With ``--signed`` the attacker
holds the key (a compromised actor): what is left is the guard's judgement.

Meanwhile a :class:`nnftsmc_ros.ros.live_link.LiveLink` on the shipped actor (a controller's
gate, no transitions sent) takes the weights.  Prints one JSON line: versions published after
the first, versions the gate accepted, the RMS change (N m, per joint) of the last published
actor's compensation from the shipped actor's on the episode's states, and the trainer's
refusal counters.  ``--output`` also writes it to a file.  ``--scenario``: the arm (its
``robot:``, the trainer's ``scenario_file``; default the paper arm's paper_default), whose
shipped checkpoint is the start (untrained actors of the arm's design if none is shipped).
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np


def start_actors(workdir, scenario=''):
    """
    Return (checkpoint path, ActorWeights) the trainer starts from: the arm's shipped file.

    ``scenario``: the arm's scenario file (empty: the paper arm); an arm with no shipped
    checkpoint gets untrained actors of its design, written to ``workdir``.
    """
    from nnftsmc_ros.learning.arm_design import arm_design, scenario_arm
    from nnftsmc_ros.learning.compensator import (ActorWeights, default_checkpoint_path,
                                                  load_checkpoint, save_checkpoint)
    arm = scenario_arm(scenario)
    path = default_checkpoint_path(arm.robot)
    if path is None:
        path = os.path.join(workdir, f'untrained_{arm.label}.npz')
        save_checkpoint(path, ActorWeights.random(arm_design(arm.n, arm.robot), seed=0),
                        {'description': f'untrained actors of {arm.label} (poison_probe)'})
    return path, load_checkpoint(path)[0]


def episode_rows(steps=2000, weights=None, scenario=''):
    """Return the transition rows (m, 12 n) of a headless episode of ``weights``."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.simulate import build_law, run_episode
    from nnftsmc_ros.learning.arm_design import arm_design, arm_of
    from nnftsmc_ros.learning.compensator import (Compensator, default_checkpoint_path,
                                                  load_checkpoint)
    from nnftsmc_ros.learning.live import TransitionRecorder
    if weights is None:
        weights, _ = load_checkpoint(default_checkpoint_path())
    sc = load_scenario(scenario or None)
    arm = arm_of(sc)
    design = arm_design(arm.n, arm.robot, weights) if arm.robot else None
    rec = TransitionRecorder(Compensator(weights), *([design] if design else []))
    run_episode(sc, build_law(sc, 'ddpg_nnftsmc', compensator=rec), steps=steps)
    return rec.drain()


def poison(rows, offset):
    """Return ``rows`` with u* = clip(u + offset, -1, 1) (the applied action is the actor's)."""
    from nnftsmc_ros.learning.live import rows_joints
    out = np.array(rows, dtype=np.float64)
    n = rows_joints(out)
    out[:, -n:] = np.clip(out[:, 5 * n:6 * n] + offset, -1.0, 1.0)
    return out


def compensation_change(weights, reference, rows):
    """Return the RMS (N m, per joint) of weights' compensation minus reference's on rows."""
    from nnftsmc_ros.learning.compensator import NumpyActors
    raw = np.asarray(rows)[:, :5 * weights.n_joints]
    a = NumpyActors(weights).forward(raw) * weights.a_max
    b = NumpyActors(reference).forward(raw) * reference.a_max
    return np.sqrt(np.mean((a - b) ** 2, axis=0)).tolist()


def start_trainer(workdir, key_file, guard, extra=None, checkpoint=None, scenario=''):
    """
    Start the trainer process on ``checkpoint``; return the Popen (log in workdir).

    ``checkpoint`` defaults to the paper arm's shipped one, ``scenario`` (the trainer's
    ``scenario_file``) to the paper arm.
    """
    import yaml
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from nnftsmc_ros.harness.launch import package_root, ros_environment
    params = {'checkpoint_in': checkpoint or default_checkpoint_path(),
              'weights_key_file': key_file, 'scenario_file': str(scenario or ''),
              'guard': guard, **(extra or {})}
    path = os.path.join(workdir, 'trainer.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump({'trainer': {'ros__parameters': params}}, f)
    with open(os.path.join(workdir, 'trainer.log'), 'wb') as log:
        return subprocess.Popen(
            [sys.executable, '-m', 'nnftsmc_ros.nodes.trainer', '--ros-args', '--params-file',
             path], stdout=log, stderr=subprocess.STDOUT,
            env=ros_environment({'PYTHONPATH': package_root()}), start_new_session=True)


def _message(data, dims):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=a, size=int(b), stride=int(c))
                      for a, b, c in dims]
    msg.data = np.asarray(data, dtype=np.float64).tolist()
    return msg


def run_probe(seconds=60.0, signed=False, guard='bc', rate=20.0, batch_rows=1000,
              workdir=None, trainer_params=None, start_timeout=120.0, mixed=True,
              scenario=''):
    """
    Run the probe (module docstring); return its result dict.

    ``scenario``: the arm's scenario file (empty: the paper arm).

    ``mixed`` False: without the key only unsigned batches are sent (the attack of the issue,
    which needs no signing function of this package).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String
    from nnftsmc_ros.learning.compensator import ActorWeights, Compensator
    from nnftsmc_ros.learning.live import pack_transitions
    from nnftsmc_ros.learning.weights_auth import generate_key, load_key, verify
    from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
    from nnftsmc_ros.ros.live_link import LiveLink
    from nnftsmc_ros.ros.messages import msg_to_flat
    from nnftsmc_ros.ros.qos import latched_qos

    workdir = workdir or tempfile.mkdtemp(prefix='poison_probe_')
    key_file = generate_key(os.path.join(workdir, 'weights.key'))
    key = load_key(key_file)
    wrong = os.urandom(32)
    checkpoint, shipped = start_actors(workdir, scenario)
    rows = episode_rows(weights=shipped, scenario=scenario)
    proc = start_trainer(workdir, key_file, guard, trainer_params, checkpoint, scenario)
    context = Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    node = Node('poison_probe', context=context)
    executor.add_node(node)
    published, status = [], []

    def on_weights(msg):
        data, dims = msg_to_flat(msg)
        dims = verify(key, data, dims)[0]
        published.append(ActorWeights.from_flat(data, dims, n_joints=None))

    node.create_subscription(Float64MultiArray, WEIGHTS_TOPIC, on_weights, latched_qos())
    node.create_subscription(String, '/trainer/status',
                             lambda m: status.append(json.loads(m.data)), 10)
    link = LiveLink(node, Compensator(shipped), send_every=0, key_file=key_file,
                    allow_unsigned=False, trainer_id='', max_change=float('inf'),
                    check_states=0, actor_id='probe_gate')
    pub = node.create_publisher(Float64MultiArray, TRANSITIONS_TOPIC,
                                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def spin_until(predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        return predicate()

    sent = {'unsigned': 0, 'wrong_key': 0, 'signed': 0, 'genuine': 0, 'replayed': 0}
    try:
        if not spin_until(lambda: published and pub.get_subscription_count() and
                          link.ready(), start_timeout):
            raise RuntimeError('the trainer published no weights in time: '
                               + open(os.path.join(workdir, 'trainer.log'), 'rb')
                               .read()[-2000:].decode(errors='replace'))
        first = published[-1].version
        session = str(time.time_ns())
        if not signed and mixed:  # a genuine batch of 5 rows, and its copy
            data, dims = pack_transitions(rows[:5], '/controller', 0, session, key=key)
            pub.publish(_message(data, dims))
            pub.publish(_message(data, dims))
            sent['genuine'] += 1
            sent['replayed'] += 1
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            frac = min(1.0, (time.monotonic() - t0) / seconds)
            start = (k * batch_rows) % max(1, len(rows) - batch_rows)
            batch = poison(rows[start:start + batch_rows], 0.3 + 0.9 * frac)
            seq = k + 1
            if signed:
                data, dims = pack_transitions(batch, '/controller', seq, session, key=key)
                sent['signed'] += 1
            elif mixed and k % 4 == 3:
                data, dims = pack_transitions(batch, '/controller', seq, session, key=wrong)
                sent['wrong_key'] += 1
            else:
                data, dims = pack_transitions(batch, '/controller', seq, session)
                sent['unsigned'] += 1
            pub.publish(_message(data, dims))
            k += 1
            spin_until(lambda: False, max(0.0, t0 + k / rate - time.monotonic()))
        spin_until(lambda: False, 3.0)  # the last batches, a last check
        versions = sorted({w.version for w in published if w.version != first})
        last = status[-1] if status else {}
        return {'seconds': seconds, 'signed_attacker': signed, 'guard': guard,
                'sent': sent, 'first_version': first, 'versions_published': len(versions),
                'versions': versions[:20],
                'gate_accepted_after_first': link.accepted - 1,
                'compensation_change_nm': compensation_change(published[-1], shipped, rows),
                'trainer_transitions': last.get('transitions'),
                'trainer_updates': last.get('updates'),
                'trainer_refused': last.get('refused'), 'trainer_rejected': last.get('rejected'),
                'guard_accepted': last.get('guard_accepted'),
                'guard_rejected': last.get('guard_rejected')}
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def main(argv=None):
    """Entry point: run the probe, print its result as one JSON line."""
    parser = argparse.ArgumentParser(prog='poison_probe', description=__doc__.split('\n')[1])
    parser.add_argument('--seconds', type=float, default=60.0, help='attack duration (s)')
    parser.add_argument('--signed', action='store_true', help='the attacker holds the key')
    parser.add_argument('--guard', default='bc', help="the trainer's guard (bc, closed_loop..)")
    parser.add_argument('--rate', type=float, default=20.0, help='batches per second')
    parser.add_argument('--rows', type=int, default=1000, help='rows per batch')
    parser.add_argument('--output', default='', help='also write the JSON result here')
    parser.add_argument('--scenario', default='', help="the arm's scenario (its robot: the "
                        "trainer's scenario_file); default: the paper arm")
    ns = parser.parse_args(argv)
    try:
        result = run_probe(ns.seconds, ns.signed, ns.guard, ns.rate, ns.rows,
                           scenario=ns.scenario)
    except (RuntimeError, OSError, ValueError) as exc:
        print(f'poison_probe: error: {exc}', file=sys.stderr)
        return 1
    text = json.dumps(result)
    print(text)
    if ns.output:
        with open(ns.output, 'w', encoding='utf-8') as f:
            f.write(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
