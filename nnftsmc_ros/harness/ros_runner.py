"""
Run one scenario through the ROS graph: arm_sim and controller as two processes, lockstep.

``run_ros_episode`` starts the two nodes with :mod:`nnftsmc_ros.harness.launch` (the way
``ros2 run`` would: the installed executables ``install/nnftsmc_ros/lib/nnftsmc_ros/
{arm_sim,controller}`` if present, else ``python -m nnftsmc_ros.nodes.<node>``; a private
DDS world) with a generated params file, lets them close the
loop over DDS in lockstep, and returns the same :class:`~nnftsmc_ros.control.simulate.Episode`
as the headless loop.  Each node writes its side of the run to an npz file when the run
ends (``record_file``, ``exit_on_done``): arm_sim the state and the applied torque,
controller the reference, s and the compute times, row k = tick k.  With ``composed`` the two
nodes (and the recorder) run as one ``composed`` process instead, same params file and
records.  Every started process is stopped on return, on error and on timeout.
"""

import itertools
import json
import os
import signal
import tempfile
import time

from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, default_gains, validate_gains
from nnftsmc_ros.control.simulate import Episode
from nnftsmc_ros.harness.launch import (gate_entries, record_gate, RECORD_PUBLISHER_DEPTH,
                                        recorded_topics, ros_args, start_node,
                                        write_params_file)
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.names import ARM_SIM_NODE, CONTROLLER_NODE, RECORDER_NODE
import numpy as np

_RECORDER_IDS = itertools.count()


def typed_gains(law, gains, scenario=None):
    """
    Return ``gains`` validated for the scenario's arm and cast to parameter types.

    Checked against the arm's defaults (``controllers.default_gains``) and joint count (a
    list of n numbers, or one number for all joints); a list comes back as floats, a number
    as the type of the paper arm's default (``nodes`` stays an int), a number for a gain whose
    default is a list as a float.
    """
    robot = getattr(scenario, 'robot', None)
    validate_gains(law, gains, n=None if scenario is None else scenario.n,
                   defaults=default_gains(law, None if robot is None else robot.name))

    def cast(key, value):
        if isinstance(value, (list, tuple)):
            return [float(v) for v in value]
        kind = type(DEFAULT_GAINS[law][key])
        return kind(value) if kind in (int, float) else float(value)

    return {key: cast(key, value) for key, value in (gains or {}).items()}


def merge_records(sim, ctl, dt):
    """
    Return the Episode from arm_sim's and controller's npz records (row k = tick k).

    Any number of joints j: arm_sim's rows are (t, q, dq, tau), 1 + 3 j columns; the
    controller's (q_d, dq_d, s, tau, compute_ns, sent), 4 j + 2 (``control.record.columns``).
    """
    rows = sim['rows']
    n = len(rows)
    j = (rows.shape[1] - 1) // 3
    crow = ctl['rows']
    if len(crow) < n:
        raise RuntimeError(f'the controller recorded {len(crow)} ticks, arm_sim {n}')
    if crow.shape[1] != 4 * j + 2:
        raise RuntimeError(f'the controller recorded {crow.shape[1]} columns, arm_sim '
                           f'{j} joints ({4 * j + 2} expected)')
    crow = crow[:n]
    wall = float(sim['wall_s'])
    compute_ns = np.nan_to_num(crow[:, 4 * j], nan=-1).astype(np.int64)  # -1: not answered

    def block(table, b, start=0):
        return table[:, start + b * j:start + (b + 1) * j].copy()

    return Episode(dt, rows[:, 0].copy(), block(rows, 0, 1), block(rows, 1, 1),
                   block(rows, 2, 1), block(crow, 0), block(crow, 1), block(crow, 2),
                   compute_ns, wall, None,
                   {'ticks_per_second': n / wall if wall > 0 else None,
                    'sim_counters': json.loads(str(sim['counters'])),
                    'controller_counters': json.loads(str(ctl['counters'])),
                    'controller_tau': block(crow, 3), 'mode': str(sim['mode']),
                    'realtime': sim['realtime'].copy(), 'sim_times': sim['times'].copy(),
                    'arrivals': sim['arrivals'].copy(),
                    'controller_sent': crow[:, 4 * j + 1].copy()})


def _tail_lines(child, n=40):
    return '\n'.join(list(child.tail)[-n:])


def bag_plan(ctl_params, bag_topics=None):
    """
    Return (topics to record, topics the start gate waits for) for a run's bag.

    Recorded: ``bag_topics``, or every topic of :data:`nnftsmc_ros.names.GRAPH_TOPICS`; the
    recorder takes the ones that appear (``/ddpg/actor_weights`` only when a trainer
    publishes it).  The gate: :func:`nnftsmc_ros.harness.launch.record_gate` of this run's
    controller parameters, among the recorded topics.
    """
    topics = recorded_topics(bag_topics)
    return topics, record_gate(ctl_params, topics)


def _check_bag_output(bag_output):
    if os.path.isdir(bag_output) and os.listdir(bag_output):
        raise FileExistsError(f'bag_output {bag_output!r} exists and is not empty')
    if os.path.exists(bag_output) and not os.path.isdir(bag_output):
        raise FileExistsError(f'bag_output {bag_output!r} exists and is not a directory')
    parent = os.path.dirname(bag_output)
    if parent:
        os.makedirs(parent, exist_ok=True)


def finish_recorder(group, child, bag_output, timeout=20.0):
    """
    SIGINT the recorder ``child`` and wait for it to finalise the bag.

    Raises RuntimeError when it does not exit with 0 within ``timeout`` s or leaves no
    ``metadata.yaml`` in ``bag_output``.
    """
    child.signal(signal.SIGINT)
    end = time.monotonic() + timeout
    while child.running() and time.monotonic() < end:
        time.sleep(0.02)
    if child.running():
        group.stop_all(sigint_timeout=0.0, sigterm_timeout=3.0)
        raise RuntimeError(f'the recorder did not finalise {bag_output} within {timeout:g} s '
                           f'after SIGINT ({child.describe()}):\n' + _tail_lines(child))
    if child.returncode != 0:
        raise RuntimeError(f'the recorder failed ({child.describe()}), bag {bag_output}:\n'
                           + _tail_lines(child))
    if not os.path.isfile(os.path.join(bag_output, 'metadata.yaml')):
        raise RuntimeError(f'the recorder exited without writing {bag_output}/metadata.yaml:\n'
                           + _tail_lines(child))


def run_ros_episode(scenario_path, law_name, gains=None, extra_controller_params=None,
                    timeout=120.0, extra_sim_params=None, workdir=None, bag_output=None,
                    bag_topics=None, composed=False):
    """
    Run ``law_name`` on the scenario through arm_sim + controller in lockstep over DDS.

    Parameters
    ----------
    scenario_path : str or None
        Scenario YAML (None: the packaged paper_default).
    law_name : str
        One of the five control laws.
    gains : dict or None
        Gain overrides for ``law_name`` (validated first).
    extra_controller_params, extra_sim_params : dict or None
        More node parameters (e.g. ``{'executor': 'single'}``).
    timeout : float
        Wall-clock limit for the whole run, s; on expiry every process is stopped and
        TimeoutError raised.
    workdir : str or None
        Where params files, logs and records go (default: a temporary directory, removed).
    bag_output : str or None
        Also record the run into this rosbag2 MCAP bag directory (must not exist, or be
        empty): a ``recorder`` process starts first, arm_sim's start gate waits for its
        subscriptions, so the bag holds every message from tick 0; at the end the recorder
        gets SIGINT and the bag is finalised (RuntimeError if it is not).
    bag_topics : list of str or None
        Topics to record (default :data:`nnftsmc_ros.names.GRAPH_TOPICS`, those that exist).
    composed : bool or list of str
        Run arm_sim and controller (and the recorder, with a bag) as nodes of one
        ``composed`` process (:mod:`nnftsmc_ros.nodes.composed`) instead of one process
        each; same params file, topics, records and bag.  A list: also these options of
        ``composed`` (e.g. ``['--no-intra-process']``).

    Returns
    -------
    Episode
        The time series; ``wall_s`` is arm_sim's time from state 0 to the end of the run,
        ``extra['ticks_per_second']`` the lockstep rate; with a bag, ``extra['bag']`` its
        directory.

    """
    scenario_path = os.path.abspath(scenario_path or default_scenario_path())
    scenario = load_scenario(scenario_path)
    gains = typed_gains(law_name, gains, scenario)
    if bag_output is not None:
        bag_output = os.path.abspath(bag_output)
        _check_bag_output(bag_output)
    own_dir = workdir is None
    tmp = tempfile.TemporaryDirectory(prefix='nnftsmc_ros_run_') if own_dir else None
    work = tmp.name if own_dir else workdir
    os.makedirs(work, exist_ok=True)
    sim_rec = os.path.join(work, 'arm_sim.npz')
    ctl_rec = os.path.join(work, 'controller.npz')
    for path in (sim_rec, ctl_rec):
        if os.path.exists(path):
            os.remove(path)
    sim_params = {'scenario_file': scenario_path, 'mode': 'lockstep', 'record_file': sim_rec,
                  'exit_on_done': True}
    ctl_params = {'scenario_file': scenario_path, 'control_law': law_name,
                  'record_file': ctl_rec, 'exit_on_done': True}
    if gains:
        ctl_params[law_name] = gains
    ctl_params.update(extra_controller_params or {})
    params = {}
    recorder_name = None
    if bag_output is not None:
        recorder_name = f'run_recorder_{os.getpid()}_{next(_RECORDER_IDS)}'
        topics, gated = bag_plan(ctl_params, bag_topics)
        params[recorder_name] = {'output': bag_output, 'topics': topics}
        if gated:  # an empty list has no type in a params file: rclpy reads it as unset
            sim_params['start_requires_subscribers'] = gate_entries(gated, recorder_name)
        # Deep publisher histories: a recorder that falls behind for a moment loses nothing.
        sim_params['publisher_depth'] = RECORD_PUBLISHER_DEPTH
        ctl_params.setdefault('publisher_depth', RECORD_PUBLISHER_DEPTH)
    sim_params.update(extra_sim_params or {})
    params[ARM_SIM_NODE] = sim_params
    params[CONTROLLER_NODE] = ctl_params
    params_file = write_params_file(os.path.join(work, 'params.yaml'), params)
    group = ProcessGroup(output=None, log_dir=work, sigint_timeout=5.0, sigterm_timeout=5.0,
                         tail_lines=200)
    order = ([RECORDER_NODE] if recorder_name else []) + [CONTROLLER_NODE, ARM_SIM_NODE]
    if composed:
        order = ['composed']
    try:
        for node in order:
            args = ros_args([params_file])
            if node == RECORDER_NODE:
                args = ros_args([params_file], remaps=[('__node', recorder_name)])
            elif node == 'composed':
                options = [] if composed is True else list(composed)
                if recorder_name:
                    options.append('--record')
                    args = args + ['-r', f'{RECORDER_NODE}:__node:={recorder_name}']
                args = options + args
            start_node(group, node, args=args)
        loop = [group.get(node) for node in order if node != RECORDER_NODE]
        deadline = time.monotonic() + timeout
        while any(c.running() for c in loop):
            for child in group.children:
                if child.returncode not in (None, 0):
                    raise RuntimeError(f'{child.name} exited with {child.returncode}:\n'
                                       + _tail_lines(child))
            if time.monotonic() > deadline:
                raise TimeoutError(f'{law_name} on {scenario.name} over ROS did not finish in '
                                   f'{timeout} s; arm_sim log:\n'
                                   + _tail_lines(loop[-1]))
            time.sleep(0.02)
        for child in loop:
            if child.returncode != 0:
                raise RuntimeError(f'{child.name} exited with {child.returncode}:\n'
                                   + _tail_lines(child))
        for path in (sim_rec, ctl_rec):
            if not os.path.exists(path):
                raise RuntimeError(f'{path} was not written; logs:\n'
                                   + ''.join(_tail_lines(c) for c in reversed(loop)))
        if recorder_name and not composed:
            finish_recorder(group, group.get(RECORDER_NODE), bag_output)
        elif recorder_name and not os.path.isfile(os.path.join(bag_output, 'metadata.yaml')):
            raise RuntimeError(f'the composed recorder did not finalise {bag_output}:\n'
                               + _tail_lines(loop[0]))
        with np.load(sim_rec) as sim, np.load(ctl_rec) as ctl:
            episode = merge_records(sim, ctl, scenario.dt)
        if bag_output is not None:
            episode.extra['bag'] = bag_output
        return episode
    finally:
        group.stop_all()
        if tmp is not None:
            tmp.cleanup()
