"""
A fleet of arms learning into one trainer: N namespaced actor graphs and one ``trainer``.

::

    nnftsmc fleet --actors 4 --episodes 3 --output /tmp/fleet
    nnftsmc fleet --actors 2 --robot panda --output /tmp/fleet_panda   # 7 joints each
    nnftsmc fleet --actors 2 --hosts --output /tmp/fleet   # one netns per host (root)

Actor k runs ``arm_sim`` + ``controller`` under the ROS namespace ``/armk`` (``--ros-args -r
__ns:=/armk``: ``/armk/joint_states``, ``/armk/effort_controller/commands``, ...) on its own
scenario, drawn once per actor from the training distribution
(:class:`nnftsmc_ros.learning.training.Randomisation`, seeded; written to
``<output>/scenarios/armk.yaml``; ``--robot ur5|panda``: drawn for that URDF arm,
:func:`nnftsmc_ros.learning.closed_loop_guard.draw_robot_scenario_dicts`, and the trainer
learns that arm, its ``scenario_file`` actor 0's), with ``ddpg_nnftsmc`` and
``learn_online``; every actor
sends its transitions to the global ``/ddpg/transitions`` (batches named
``actor=armk;session=..;seq=..``) and takes the trainer's signed weights from
``/ddpg/actor_weights``.  A monitor process (``fleet monitor``, next to the trainer) writes
the trainer's status to ``<output>/monitor.json`` (with ``--states`` also the weight versions
on ``/armk/controller/state``, its ``compensator_version``: 1 kHz per actor, a measurable
CPU cost); the weight
versions each actor accepted come from its controller's log.  ``--hosts``: the trainer and
the monitor on one network namespace, each actor on its own
(:class:`nnftsmc_ros.harness.netns.TestLan`, UDP only, discovery over the LAN).
``--discovery-server``: discovery through a Fast DDS discovery server in the trainer's
namespace (:mod:`nnftsmc_ros.harness.discovery_server`) instead of multicast;
``--block-multicast`` (with ``--hosts``) drops all multicast on every host (nftables), so
that nothing else could work.  ``--fresh``: the trainer and the actors start from the same
untrained actors (version 0) instead of the arm's shipped checkpoint (also when the arm
has none shipped), so that the held-out error has something to learn; ``--target`` (the
paper arm only): the report gives the wall time from the first
episode's start until the held-out error (:func:`held_out_error`) first reached it.  Writes
``report.json`` and ``report.md``.  See ``doc/fleet.md``.
"""

import argparse
import json
import os
import shutil
import sys
import time

from nnftsmc_ros.harness import discovery_server as ds
from nnftsmc_ros.harness.launch import (node_command, ros_args, ros_environment,
                                        write_params_file)
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.learning.compensator import (ActorWeights, default_checkpoint_path,
                                              load_checkpoint, save_checkpoint)
from nnftsmc_ros.names import (ARM_SIM_NODE, CONTROLLER_NODE, DONE_NAME, TRAINER_NODE,
                               TRAINER_STATUS_TOPIC, WEIGHTS_TOPIC)
import numpy as np

#: Sim time step of the fleet's scenarios, s (the training distribution's).
DT = 0.001
#: The held-out error target of the scaling measurement (``--target``), N^2 m^2: see
#: doc/fleet.md, *Scaling against a held-out target*.
DEFAULT_TARGET = 0.03


def namespace(k):
    """Return the ROS namespace of actor k ('/arm0', ...)."""
    return f'/arm{int(k)}'


def sample_scenario(rng, name, duration, ranges=None):
    """
    Return a scenario dict drawn from the training distribution (``Randomisation``).

    Payload, friction, disturbance, model error, a multi-sine per joint (1-3 sines, total
    amplitude, frequencies, offset) and, for half the draws, an initial position error;
    ``p_default`` of the draws get q_d = sin t from rest on the default plant (as the
    training arms, :class:`nnftsmc_ros.learning.training.VecArms`); ``ranges`` None: the
    default ``Randomisation()`` (imported here: learning.training imports torch, which
    ``fleet --help`` does not need).
    """
    from nnftsmc_ros.learning.training import Randomisation
    r = Randomisation() if ranges is None else ranges
    if rng.random() < r.p_default:
        reference = [{'offset': 0.0, 'sines': [{'amplitude': 1.0, 'frequency': 1.0,
                                                'phase': 0.0}]} for _ in range(2)]
        position = [0.0, 0.0]
    else:
        reference = []
        for _ in range(2):
            n = int(rng.integers(1, 4))
            share = rng.dirichlet(np.ones(n)) * rng.uniform(*r.amplitude)
            reference.append({'offset': float(rng.uniform(*r.offset)), 'sines': [
                {'amplitude': float(a), 'frequency': float(rng.uniform(*r.frequency)),
                 'phase': float(rng.uniform(0.0, 2 * np.pi))} for a in share]})
        err = rng.uniform(-r.initial_error, r.initial_error, 2) if rng.random() < 0.5 else (
            np.zeros(2))
        position = [float(reference[j]['offset'] + err[j]) for j in range(2)]
    return {'name': name, 'description': 'fleet actor, drawn from the training distribution',
            'duration': float(duration), 'dt': DT,
            'initial_state': {'position': position, 'velocity': [0.0, 0.0]},
            'reference': reference,
            'plant': {'payload_scale': float(rng.uniform(*r.payload)),
                      'friction': float(rng.uniform(*r.friction)),
                      'disturbance_amplitude': float(rng.uniform(*r.disturbance))},
            'model_error': float(rng.uniform(*r.model_error))}


def write_scenarios(directory, n, seed, duration, robot=None):
    """
    Write actor k's scenario to ``directory/armk.yaml`` for k < n; return the paths.

    ``robot`` (a shipped URDF arm's name; None: the paper's arm): the draws of that arm
    (:func:`~nnftsmc_ros.learning.closed_loop_guard.draw_robot_scenario_dicts`, ``seed``).
    """
    import yaml
    from nnftsmc_ros.arm.scenario import load_scenario, scenario_from_dict
    os.makedirs(directory, exist_ok=True)
    rng = np.random.default_rng(seed)
    drawn = None
    if robot not in (None, 'paper_arm'):
        from nnftsmc_ros.arm.urdf_model import UrdfModel
        from nnftsmc_ros.learning.closed_loop_guard import draw_robot_scenario_dicts
        spec = load_scenario(f'{robot}_default').robot
        drawn = draw_robot_scenario_dicts(n, seed, spec, UrdfModel.load(spec.source),
                                          duration, DT)
    paths = []
    for k in range(n):
        if drawn is None:
            data = sample_scenario(rng, f'fleet_arm{k}', duration)
        else:
            data = dict(drawn[k], name=f'fleet_arm{k}',
                        description=f'fleet actor, drawn for {robot}')
        scenario_from_dict(data)  # validate
        path = os.path.join(directory, f'arm{k}.yaml')
        with open(path, 'w', encoding='utf-8') as f:
            yaml.safe_dump(data, f, sort_keys=False)
        paths.append(path)
    return paths


def start(group, name, node, args=(), prefix=(), env=None):
    """Start ``node`` as child ``name`` of ``group``, behind ``prefix`` (``ip netns exec``)."""
    command = node_command(node)
    extra = dict(command.env)
    extra.update(env or {})
    return group.start(name, list(prefix) + command.argv + list(args),
                       env=ros_environment(extra), inherit_env=False)


def actor_params(k, scenario_path, work, law='ddpg_nnftsmc', learn=True, checkpoint='',
                 exploration=0.02, key_file=''):
    """Return {node key: params} of actor k's arm_sim and controller (lockstep)."""
    ns = namespace(k)
    sim = {'scenario_file': scenario_path, 'mode': 'lockstep', 'exit_on_done': True,
           'record_file': os.path.join(work, f'arm{k}_arm_sim.npz')}
    ctl = {'scenario_file': scenario_path, 'control_law': law, 'exit_on_done': True,
           'done_topic': DONE_NAME, 'record_file': os.path.join(work, f'arm{k}_controller.npz')}
    if learn:
        ctl.update({'checkpoint': checkpoint or default_checkpoint_path(),
                    'learn_online': True, 'exploration_sigma': float(exploration),
                    'actor_id': f'arm{k}'})
        if key_file:
            ctl['weights_key_file'] = key_file
    elif checkpoint:
        ctl['checkpoint'] = checkpoint
    return {f'{ns}/{ARM_SIM_NODE}': sim, f'{ns}/{CONTROLLER_NODE}': ctl}


def start_actor(group, k, params, work, prefix=(), env=None):
    """Start actor k's controller and arm_sim in ``/armk``; return the two children."""
    path = write_params_file(os.path.join(work, f'arm{k}_params.yaml'), params)
    remap = [('__ns', namespace(k))]
    return [start(group, f'arm{k}_{node}', node, ros_args([path], remaps=remap), prefix, env)
            for node in (CONTROLLER_NODE, ARM_SIM_NODE)]


def wait_children(children, timeout, what, keep=()):
    """Wait until every child exited 0 (``keep``: must not exit); RuntimeError / TimeoutError."""
    deadline = time.monotonic() + timeout
    while any(c.running() for c in children):
        for c in list(children) + list(keep):
            if c.returncode not in (None, 0):
                raise RuntimeError(f'{c.name} exited with {c.returncode}: {c.describe()}')
        if time.monotonic() > deadline:
            raise TimeoutError(f'{what} did not finish in {timeout} s: '
                               + ' | '.join(c.describe() for c in children if c.running()))
        time.sleep(0.05)
    for c in children:
        if c.returncode != 0:
            raise RuntimeError(f'{c.name} exited with {c.returncode}: {c.describe()}')


# -- the monitor (a ROS process next to the trainer) -------------------------------------


def monitor_main(argv):
    """Write the trainer's status history and each actor's weight versions to a JSON file."""
    parser = argparse.ArgumentParser(prog='fleet monitor')
    parser.add_argument('--actors', type=int, required=True)
    parser.add_argument('--out', required=True)
    parser.add_argument('--weights-out', default='',
                        help='write every weights message received (t, flat data) to this npz')
    parser.add_argument('--states', action='store_true',
                        help='also follow /armk/controller/state (1 kHz per actor: costs '
                        'about a quarter of a core for 4 actors)')
    ns = parser.parse_args(argv)
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String
    rclpy.init()
    node = rclpy.create_node('fleet_monitor')
    state = {'weights_seen': False, 'status': None, 'history': [],
             'versions': {f'arm{k}': [] for k in range(ns.actors)}, 'started': time.time()}
    t0 = time.monotonic()

    def on_status(msg):
        try:
            status = json.loads(msg.data)
        except ValueError:
            return
        state['status'] = status
        state['history'].append(history_entry(status, time.monotonic() - t0))

    def on_state(k):
        def callback(msg):
            if len(msg.data) >= 12:  # state_layout(n): compensator_version next to last
                versions = state['versions'][f'arm{k}']
                v = int(msg.data[-2])
                if not versions or versions[-1] != v:
                    versions.append(v)
        return callback

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    weights_log = []

    def on_weights(msg):
        state['weights_seen'] = True
        if ns.weights_out:
            weights_log.append((round(time.monotonic() - t0, 3),
                                np.asarray(msg.data, dtype=np.float64),
                                [(d.label, d.size, d.stride) for d in msg.layout.dim]))

    node.create_subscription(Float64MultiArray, WEIGHTS_TOPIC, on_weights, latched)
    node.create_subscription(String, TRAINER_STATUS_TOPIC, on_status, 10)
    for k in range(ns.actors if ns.states else 0):
        node.create_subscription(Float64MultiArray,
                                 f'{namespace(k)}/{CONTROLLER_NODE}/state', on_state(k), 100)
    last_write = 0.0
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() - last_write > 0.5:
                last_write = time.monotonic()
                tmp = ns.out + '.tmp'
                with open(tmp, 'w', encoding='utf-8') as f:
                    json.dump(state, f)
                os.replace(tmp, ns.out)
    except KeyboardInterrupt:
        pass
    finally:
        with open(ns.out + '.tmp', 'w', encoding='utf-8') as f:
            json.dump(state, f)
        os.replace(ns.out + '.tmp', ns.out)
        if ns.weights_out and weights_log:
            save_weights_log(ns.weights_out, weights_log)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def history_entry(status, t):
    """
    Return the monitor's history entry of one trainer status (``~/status`` JSON) at t s.

    ``mse``: per joint (j1 ... jn of ``guard_last``, any n) the published actor's held-out
    MSE to u*.
    """
    last = status.get('guard_last') or {}
    joints = sorted(int(key[1:]) for key in last if key[:1] == 'j' and key[1:].isdigit())
    return {'t': round(t, 3), 'transitions': status.get('transitions'),
            'held_out': status.get('held_out'), 'updates': status.get('updates'),
            'version': status.get('version'),
            'mse': [(last.get(f'j{j}') or {}).get('mse_published') for j in joints]}


def save_weights_log(path, log):
    """Write [(t s, flat data, dims)] of received weights messages to an npz (same layouts)."""
    log = [entry for entry in log if len(entry[1]) == len(log[0][1])]
    np.savez(path, t=np.array([e[0] for e in log], dtype=np.float64),
             data=np.stack([e[1] for e in log]), dims=np.array(json.dumps(log[0][2])))


def versions_from_logs(log_dir, n):
    """Return {armk: [versions accepted, in order]} from the controllers' logs."""
    import glob
    import re
    pattern = re.compile(r'actor weights: accepted version (\d+)')
    out = {}
    for k in range(n):
        versions = []
        paths = glob.glob(os.path.join(log_dir, 'episode*', f'arm{k}_controller*.log'))
        for path in sorted(paths, key=lambda p: int(re.search(r'episode(\d+)', p).group(1))):
            with open(path, 'r', encoding='utf-8', errors='replace') as f:
                versions += [int(v) for v in pattern.findall(f.read())]
        out[f'arm{k}'] = versions
    return out


def read_monitor(path):
    """Return the monitor's state (an empty dict while it has written nothing)."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def wait_monitor(path, predicate, timeout, alive=lambda: True):
    """Wait until ``predicate(state)``; return the state (None on timeout / death)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and alive():
        state = read_monitor(path)
        if state and predicate(state):
            return state
        time.sleep(0.2)
    return None


def _rows(state):
    actors = (state.get('status') or {}).get('actors') or {}
    return sum(a.get('rows', 0) for a in actors.values())


def settle(path, quiet=2.0, timeout=20.0):
    """
    Return the monitor's state once the trainer's row counts stopped changing for ``quiet`` s.

    The last batches of an episode may still be queued in a busy trainer when the actors
    exit; reading the status at once would count them as missing.
    """
    end = time.monotonic() + timeout
    state = read_monitor(path)
    last, since = _rows(state), time.monotonic()
    while time.monotonic() < end:
        time.sleep(0.25)
        state = read_monitor(path)
        if _rows(state) != last:
            last, since = _rows(state), time.monotonic()
        elif time.monotonic() - since >= quiet:
            break
    return state


# -- the held-out error against a target -------------------------------------------------


def held_out_error(entry):
    """
    Return the held-out error of one monitor entry, or None before the first evaluation.

    The largest over the joints of the held-out MSE of the published actor to u* (normalised
    actions a / a_max through tanh, dimensionless: the supervised target of the warm start,
    ``guard_last`` ``mse_published``): every joint is at or below it.  An entry of fewer
    than two joints (every arm here has two or more) is incomplete: None.
    """
    mse = entry.get('mse') or []
    if len(mse) < 2 or any(m is None for m in mse):
        return None
    return float(max(mse))


def held_out_series(history):
    """Return [(t s, held-out error)] of a monitor history, entries without one left out."""
    out = []
    for entry in history or []:
        err = held_out_error(entry)
        if err is not None and entry.get('t') is not None:
            out.append((float(entry['t']), err))
    return out


def crossing_time(series, target):
    """Return the first t of ``series`` [(t, error)] with error <= ``target``, else None."""
    target = float(target)
    for t, err in series:
        if err <= target:
            return t
    return None


def crossing_entry(history, target):
    """Return the first monitor entry whose held-out error is <= ``target``, else None."""
    for entry in history or []:
        err = held_out_error(entry)
        if err is not None and err <= float(target):
            return entry
    return None


def time_to_target(state, target, t_zero):
    """
    Return the wall time, s, from ``t_zero`` (epoch s) until the held-out error <= ``target``.

    ``state``: the monitor's state (``started``: its epoch time at ``t`` = 0); None if the
    error never got there.
    """
    t = crossing_time(held_out_series(state.get('history')), target)
    if t is None or state.get('started') is None:
        return None
    return float(state['started']) + t - float(t_zero)


#: Seed of the fixed evaluation set (not a seed the fleet's scenarios use by default).
EVAL_SEED = 20261216


def fixed_eval_set(design, arms=16, ticks=2000, every=10, seed=EVAL_SEED):
    """
    Return (Gamma (m, 2, obs_dim) scaled, u* (m, 2)): a fixed held-out set of the fleet's task.

    ``arms`` arms drawn from the training distribution (:class:`VecArms`, ``seed``) under the
    time-delay expert for ``ticks`` ticks of 1 ms, every ``every``-th tick kept: the same
    rows whatever the number of actors, unlike the trainer's own held-out set (the most
    recent transitions of whichever actors sent them).
    """
    from nnftsmc_ros.learning.live import RewardWeights
    from nnftsmc_ros.learning.training import LAW_GAINS, Randomisation, VecArms
    env = VecArms(arms, DT, design, dict(LAW_GAINS), Randomisation(), RewardWeights(),
                  seed=seed)
    obs = env.reset()
    xs, ys = [], []
    for k in range(int(ticks)):
        nxt, _, u_star = env.step(env.expert())
        if k % int(every) == 0:
            xs.append(obs.astype(np.float64))
            ys.append(u_star)
        obs = nxt
    return np.concatenate(xs), np.concatenate(ys)


def eval_error(weights, eval_set):
    """Return the larger over the joints of the actors' MSE to u* on ``eval_set``."""
    from nnftsmc_ros.learning.compensator import NumpyActors
    obs, u_star = eval_set
    raw = (obs * weights.feature_scale[None]).reshape(obs.shape[0], -1)
    out = NumpyActors(weights).forward(raw)
    return float(np.max(np.mean((out - u_star) ** 2, axis=0)))


def eval_weights_log(path, eval_set):
    """Return [(t s, version, error on ``eval_set``)] of a saved weights log."""
    from nnftsmc_ros.learning.weights_auth import split_auth
    with np.load(path, allow_pickle=False) as f:
        t, data, dims = f['t'], f['data'], json.loads(str(f['dims']))
    dims, _ = split_auth([tuple(d) for d in dims])
    out = []
    for ti, row in zip(t, data):
        weights = ActorWeights.from_flat(row, dims, n_joints=None)
        out.append((float(ti), int(weights.version), eval_error(weights, eval_set)))
    return out


def target_report(state, target, t_zero, weights_file, say=print):
    """
    Return the report entries of the held-out target (``--target``).

    ``time_to_target_s``: wall time from the first episode's start (``t_zero``, epoch s)
    until the first published actors whose error on :func:`fixed_eval_set` is <= ``target``
    (the monitor's receipt time); ``eval_error``: [t s since t_zero, version, error] of
    every publication; ``trainer_held_out_crossing_s``: the same crossing of the trainer's
    own held-out error (non-stationary: its set follows the actors' latest transitions).
    """
    out = {'target': float(target), 'time_to_target_s': None, 'eval_error': [],
           'trainer_held_out_crossing_s': None, 'at_target': None}
    if t_zero is None or state.get('started') is None:
        return out
    out['trainer_held_out_crossing_s'] = time_to_target(state, target, t_zero)
    if not os.path.isfile(weights_file):
        say('[fleet] no weights history: the target crossing is unknown')
        return out
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    shipped, _ = load_checkpoint(default_checkpoint_path())
    design = CompensatorDesign(tuple(shipped.feature_scale[0]), tuple(shipped.a_max))
    offset = float(state['started']) - float(t_zero)
    log = [(round(t + offset, 3), v, e) for t, v, e in
           eval_weights_log(weights_file, fixed_eval_set(design))]
    out['eval_error'] = log
    t = crossing_time([(t, e) for t, _, e in log], target)
    out['time_to_target_s'] = t
    if t is not None:
        version = next(v for ti, v, _ in log if ti == t)
        out['at_target'] = {'version': version, 'updates': version - log[0][1]}
    return out


def write_untrained_checkpoint(path, seed=0, arm=None):
    """
    Write untrained actors (version 0) of ``arm`` (:class:`.arm_design.Arm`) to ``path``.

    The paper arm (``arm`` None): feature scales and compensation bounds are the shipped
    checkpoint's (so the controllers use the same features); a URDF arm: its
    :func:`~nnftsmc_ros.learning.arm_design.arm_design`, one actor per joint.  The layers are
    drawn fresh (:meth:`ActorWeights.random`, ``seed``).
    """
    if arm is not None and arm.robot is not None:
        from nnftsmc_ros.learning.arm_design import arm_design
        weights = ActorWeights.random(arm_design(arm.n, arm.robot), seed=int(seed), version=0)
    else:
        shipped, _ = load_checkpoint(default_checkpoint_path())
        weights = ActorWeights.random(hidden=shipped.hidden, seed=int(seed), version=0)
        weights = ActorWeights(weights.layers, shipped.feature_scale, shipped.a_max, version=0)
    save_checkpoint(path, weights, {'description': 'untrained actors (fleet --fresh)',
                                    'seed': int(seed)})
    return path


# -- the run ----------------------------------------------------------------------------


def run_fleet(n, episodes, output, seed=0, duration=2.0, hosts=False, warm_updates=300,
              exploration=0.02, timeout=300.0, say=print, lan_id=None, discovery_server=False,
              discovery_port=ds.DEFAULT_PORT, block_multicast=False, fresh=False,
              target=None, startup_timeout=120.0, robot=None):
    """
    Run ``episodes`` episodes of ``n`` actors into one trainer; return the report dict.

    ``discovery_server``: a Fast DDS discovery server (``discovery_port``) in the trainer's
    namespace (or on 127.0.0.1) and every process its client; ``block_multicast`` (hosts
    only): all multicast dropped on every host; ``fresh``: trainer and actors start from
    untrained actors; ``target``: held-out error whose crossing time the report gives;
    ``robot``: the arm of every actor and of the trainer (None: the paper's arm).
    """
    if block_multicast and not hosts:
        raise ValueError('block_multicast needs hosts (network namespaces)')
    robot = None if robot in (None, '', 'paper_arm') else str(robot)
    if target is not None and robot is not None:
        raise ValueError('target: the fixed evaluation set is of the paper arm (no --robot)')
    output = os.path.abspath(output)
    work = os.path.join(output, 'work')
    os.makedirs(work, exist_ok=True)
    scenarios = write_scenarios(os.path.join(output, 'scenarios'), n, seed, duration, robot)
    key_file = os.path.join(output, 'weights.key')
    monitor_file = os.path.join(output, 'monitor.json')
    weights_file = os.path.join(output, 'weights_history.npz')
    for path in (monitor_file, weights_file):
        if os.path.exists(path):
            os.remove(path)
    from nnftsmc_ros.learning.arm_design import scenario_arm
    arm = scenario_arm(scenarios[0] if robot is not None else '')
    start_checkpoint = default_checkpoint_path(robot)
    if start_checkpoint is None and not fresh:
        say(f'[fleet] no shipped checkpoint for {arm.label}: starting from untrained actors')
    if fresh or start_checkpoint is None:
        start_checkpoint = write_untrained_checkpoint(os.path.join(output, 'untrained.npz'),
                                                      seed, arm)
    server_install = ds.find_server() if discovery_server else None  # error before any start
    lan = None
    trainer_prefix, actor_prefix = (), {k: () for k in range(n)}
    env = {}
    if hosts:
        from nnftsmc_ros.harness import netns
        reason = netns.available()
        if reason:
            raise RuntimeError(f'--hosts: {reason}')
        lan = netns.TestLan(['trainer'] + [f'a{k}' for k in range(n)], run_id=lan_id).up()
        trainer_prefix = lan.prefix('trainer')
        actor_prefix = {k: lan.prefix(f'a{k}') for k in range(n)}
        env = {key: lan.env()[key] for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                               'FASTDDS_BUILTIN_TRANSPORTS')}
        if block_multicast:
            for host in lan.hosts:
                lan.block_multicast(host)
    server_ip = lan.addresses['trainer'] if lan is not None else '127.0.0.1'
    if discovery_server:
        env.update(ds.client_env(server_ip, discovery_port))
    log_dir = os.path.join(output, 'logs')
    t_start = time.monotonic()
    episode_walls = []
    t_zero = None
    multicast_dropped = None
    try:
        with ProcessGroup(output=None, log_dir=log_dir, sigint_timeout=10.0) as group:
            if discovery_server:
                ds.start_server(group, server_ip, discovery_port, trainer_prefix,
                                install=server_install)
                say(f'[fleet] discovery server on {server_ip}:{discovery_port}')
            trainer_out = os.path.join(output, 'trainer.npz')
            trainer = start(group, TRAINER_NODE, TRAINER_NODE, ros_args(params=[
                ('checkpoint_in', start_checkpoint), ('checkpoint_out', trainer_out),
                ('seed', int(seed)), ('warm_updates', int(warm_updates)),
                ('weights_key_file', key_file)]
                + ([('scenario_file', scenarios[0])] if robot is not None else [])),
                trainer_prefix, env)
            monitor = group.start('monitor', list(trainer_prefix) + [
                sys.executable, '-m', 'nnftsmc_ros.tools.fleet', 'monitor', '--actors',
                str(n), '--out', monitor_file, '--weights-out', weights_file],
                env=ros_environment(env), inherit_env=False)
            if wait_monitor(monitor_file, lambda s: s.get('weights_seen'), startup_timeout,
                            lambda: trainer.running() and monitor.running()) is None:
                raise RuntimeError(f'the trainer did not publish weights within '
                                   f'{startup_timeout:g} s: ' + trainer.describe() + ' | '
                                   + monitor.describe())
            say(f'[fleet] trainer up ({time.monotonic() - t_start:.1f} s); {n} actors, '
                f'{episodes} episodes of {duration:g} s')
            for e in range(episodes):
                t0 = time.monotonic()
                t_zero = time.time() if t_zero is None else t_zero
                ep_work = os.path.join(work, f'episode{e}')
                os.makedirs(ep_work, exist_ok=True)
                with ProcessGroup(output=None, log_dir=os.path.join(log_dir, f'episode{e}'),
                                  sigint_timeout=5.0) as actors:
                    children = []
                    for k in range(n):
                        params = actor_params(k, scenarios[k], ep_work, key_file=key_file,
                                              exploration=exploration,
                                              checkpoint=start_checkpoint)
                        children += start_actor(actors, k, params, ep_work,
                                                actor_prefix[k], env)
                    wait_children(children, timeout, f'episode {e}', [trainer])
                episode_walls.append(time.monotonic() - t0)
                state = read_monitor(monitor_file)
                status = state.get('status') or {}
                say(f'[fleet] episode {e + 1}/{episodes}: {episode_walls[-1]:.1f} s, trainer '
                    f"{status.get('transitions')} transitions, version {status.get('version')}, "
                    f"lost {status.get('lost_batches')}")
            state = settle(monitor_file)
            state['versions'] = versions_from_logs(log_dir, n)
            if block_multicast:
                multicast_dropped = {h: lan.multicast_dropped(h) for h in lan.hosts}
    finally:
        if lan is not None:
            lan.down()
    wall = time.monotonic() - t_start
    report = make_report(n, episodes, duration, state, episode_walls, wall, hosts, seed)
    report.update({'discovery_server': (ds.locator(server_ip, discovery_port)
                                        if discovery_server else None),
                   'multicast_blocked': bool(block_multicast),
                   'multicast_dropped': multicast_dropped, 'fresh': bool(fresh)})
    series = held_out_series(state.get('history'))
    report['held_out_error_first_last'] = [series[0][1], series[-1][1]] if series else None
    if target is not None:
        report.update(target_report(state, target, t_zero, weights_file, say))
    write_report(output, report)
    return report


def make_report(n, episodes, duration, state, episode_walls, wall, hosts, seed):
    """Return the report dict from the monitor's state and the episode wall times."""
    status = state.get('status') or {}
    actors = status.get('actors') or {}
    rows = sum(a.get('rows', 0) for a in actors.values())
    learn_wall = sum(episode_walls)
    return {
        'actors': n, 'episodes': episodes, 'episode_s': duration, 'hosts': bool(hosts),
        'seed': seed, 'wall_s': round(wall, 2), 'episode_wall_s': [round(w, 2)
                                                                   for w in episode_walls],
        'transitions_received': rows,
        'transitions_per_s': rows / learn_wall if learn_wall > 0 else None,
        'per_actor_transitions_per_s': (rows / learn_wall / n) if learn_wall > 0 else None,
        'sim_realtime_factor': (n * episodes * duration / learn_wall) if learn_wall else None,
        'lost_batches': status.get('lost_batches'), 'per_actor': actors,
        'versions_seen': state.get('versions', {}), 'trainer_version': status.get('version'),
        'trainer_updates': status.get('updates'),
        'held_out_mse': [[h['t'], h['updates'], h['mse']] for h in state.get('history', [])
                         if h.get('mse') and h['mse'][0] is not None][::10],
        'loadavg': open('/proc/loadavg').read().split()[:3]}


def write_report(output, report):
    """Write ``report.json`` and ``report.md``."""
    with open(os.path.join(output, 'report.json'), 'w', encoding='utf-8') as f:
        json.dump(report, f, indent=1)
    lines = [f"# Fleet run: {report['actors']} actors x {report['episodes']} episodes of "
             f"{report['episode_s']} s ({'hosts' if report['hosts'] else 'local'})", '',
             f"- wall time {report['wall_s']} s (episodes {report['episode_wall_s']})",
             f"- transitions into the trainer: {report['transitions_received']} "
             f"({report['transitions_per_s'] or 0:.0f}/s, "
             f"{report['per_actor_transitions_per_s'] or 0:.0f}/s per actor)",
             f"- lost batches: {report['lost_batches']}",
             f"- trainer version {report['trainer_version']}, updates "
             f"{report['trainer_updates']}", f"- load average {report['loadavg']}",
             f"- discovery server: {report.get('discovery_server')}, multicast blocked: "
             f"{report.get('multicast_blocked')} (dropped {report.get('multicast_dropped')})",
             f"- trainer's held-out error first/last: "
             f"{report.get('held_out_error_first_last')}",
             f"- error on the fixed evaluation set: target {report.get('target')} reached "
             f"{report.get('time_to_target_s')} s after the first episode's start "
             f"(at {report.get('at_target')}); publications [t s, version, error]: "
             f"{report.get('eval_error')}", '',
             '| actor | batches | rows | lost | sessions | versions run |',
             '|---|---|---|---|---|---|']
    for actor, c in sorted(report['per_actor'].items()):
        lines.append(f"| {actor} | {c['batches']} | {c['rows']} | {c['lost']} | "
                     f"{c['sessions']} | {report['versions_seen'].get(actor, [])} |")
    lines += ['', 'Held-out MSE of the published actor to u* (t s, updates, [j1, j2]):', '']
    lines += [f'- {t} s, {u}: {m}' for t, u, m in report['held_out_mse']]
    with open(os.path.join(output, 'report.md'), 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines) + '\n')


def find_nft():
    """Return the path of ``nft`` (nftables: PATH, /usr/sbin, /sbin), or None."""
    path = os.pathsep.join([os.environ.get('PATH', ''), '/usr/sbin', '/sbin'])
    return shutil.which('nft', path=path)


def main(argv=None):
    """Parse the arguments and run the fleet (or, ``monitor``, the monitor process)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['monitor']:
        return monitor_main(argv[1:])
    parser = argparse.ArgumentParser(prog='fleet', description=__doc__.split('\n\n')[0])
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser.formatter_class = HelpFormatter
    parser.add_argument('--actors', type=int, default=2, help='number of actor graphs')
    parser.add_argument('--episodes', type=int, default=2)
    parser.add_argument('--duration', type=float, default=2.0, help='episode length, s')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--warm-updates', type=int, default=300)
    parser.add_argument('--exploration', type=float, default=0.02)
    parser.add_argument('--hosts', action='store_true',
                        help='one network namespace per actor + one for the trainer (root)')
    parser.add_argument('--discovery-server', action='store_true',
                        help="discovery through a Fast DDS discovery server in the trainer's "
                        'namespace (127.0.0.1 without --hosts), no multicast')
    parser.add_argument('--discovery-port', type=int, default=ds.DEFAULT_PORT,
                        help='UDP port of the discovery server')
    parser.add_argument('--block-multicast', action='store_true',
                        help='with --hosts: drop all multicast on every host (nftables)')
    parser.add_argument('--fresh', action='store_true',
                        help='trainer and actors start from untrained actors (version 0), '
                        'not the shipped checkpoint')
    parser.add_argument('--target', type=float, default=None,
                        help="held-out error (max over the joints of the published actors' "
                        'MSE to u* on a fixed evaluation set, normalised actions) whose '
                        f'crossing time the report gives; measured with --fresh: '
                        f'{DEFAULT_TARGET:g}')
    parser.add_argument('--robot', default=None,
                        help='the arm of every actor: ur5, panda (default: the paper arm)')
    parser.add_argument('--timeout', type=float, default=300.0, help='per episode, s')
    parser.add_argument('--output', required=True, help='run directory')
    ns = parser.parse_args(argv)
    if ns.actors < 1 or ns.episodes < 1:
        parser.error('--actors and --episodes must be >= 1')
    if ns.block_multicast and not ns.hosts:
        parser.error('--block-multicast needs --hosts')
    if ns.block_multicast and find_nft() is None:
        print('fleet: error: --block-multicast needs nft (nftables), which is not installed '
              '(apt-get install nftables)', file=sys.stderr)
        return 1
    if ns.target is not None and not (ns.target > 0 and np.isfinite(ns.target)):
        parser.error('--target must be a finite number > 0')
    if ns.target is not None and ns.robot not in (None, 'paper_arm'):
        parser.error("--target: the fixed evaluation set is the paper arm's (no --robot)")
    try:
        report = run_fleet(ns.actors, ns.episodes, ns.output, ns.seed, ns.duration, ns.hosts,
                           ns.warm_updates, ns.exploration, ns.timeout,
                           discovery_server=ns.discovery_server,
                           discovery_port=ns.discovery_port,
                           block_multicast=ns.block_multicast, fresh=ns.fresh,
                           target=ns.target, robot=ns.robot)
    except ds.DiscoveryServerError as exc:
        print(f'fleet: {exc}', file=sys.stderr)
        return 2
    keys = ('transitions_per_s', 'lost_batches', 'trainer_version', 'wall_s',
            'time_to_target_s')
    print(json.dumps({k: report[k] for k in keys if k in report}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
