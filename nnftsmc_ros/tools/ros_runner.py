"""
Run one scenario through the ROS graph: arm_sim and controller as two processes, lockstep.

``run_ros_episode`` starts the two nodes the way ``ros2 run`` would (the installed
executables ``install/nnftsmc_ros/lib/nnftsmc_ros/{arm_sim,controller}`` if present, else
``python -m nnftsmc_ros.nodes.<node>``) with a generated params file, lets them close the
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
import subprocess
import sys
import tempfile
import time

from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.control.simulate import Episode
from nnftsmc_ros.tools.procs import ProcessGroup
import numpy as np
import yaml

#: Topics of the graph a bag of a run holds (those that exist in the run).
GRAPH_TOPICS = ('/joint_states', '/effort_controller/commands', '/reference', '/clock',
                '/controller/state', '/arm_sim/done', '/ddpg/transitions', '/ddpg/actor_weights')
#: With a bag, the loop topics' publisher history depth (arm_sim and controller).
RECORD_PUBLISHER_DEPTH = 1000
_RECORDER_IDS = itertools.count()
_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
_INSTALL = os.path.join(_ROOT, 'install', 'nnftsmc_ros')


def node_command(node):
    """
    Return (argv, extra environment) that start ``node`` (``arm_sim`` or ``controller``).

    The installed executable needs its site-packages on PYTHONPATH, as ``source
    install/setup.bash`` would provide; without an install the module runs from the source.
    """
    exe = os.path.join(_INSTALL, 'lib', 'nnftsmc_ros', node)
    if os.access(exe, os.X_OK):
        site = os.path.join(_INSTALL, 'lib', f'python{sys.version_info[0]}.{sys.version_info[1]}',
                            'site-packages')
        return [exe], {'PYTHONPATH': site}
    return [sys.executable, '-m', f'nnftsmc_ros.nodes.{node}'], {'PYTHONPATH': _ROOT}


def ros_environment(extra=None):
    """Return os.environ with LOCALHOST discovery and a domain id (kept if already set)."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    env['PYTHONUNBUFFERED'] = '1'
    for key, value in (extra or {}).items():
        if key == 'PYTHONPATH' and env.get('PYTHONPATH'):
            value = value + os.pathsep + env['PYTHONPATH']
        env[key] = value
    return env


def typed_gains(law, gains):
    """Return ``gains`` validated and cast to the parameter types of DEFAULT_GAINS."""
    validate_gains(law, gains)
    return {key: type(DEFAULT_GAINS[law][key])(value) for key, value in (gains or {}).items()}


def start_node(node, params_file, log_path, env_extra=None, ros_args=()):
    """
    Start ``node`` with ``--ros-args --params-file params_file``; return the Popen.

    A bare Popen for callers that manage it themselves; ``run_ros_episode`` uses
    :class:`nnftsmc_ros.tools.procs.ProcessGroup` instead.
    """
    argv, env = node_command(node)
    env.update(env_extra or {})
    log = open(log_path, 'wb')
    try:
        return subprocess.Popen(argv + ['--ros-args', '--params-file', params_file]
                                + list(ros_args), stdout=log, stderr=subprocess.STDOUT,
                                env=ros_environment(env), start_new_session=True)
    finally:
        log.close()


def stop_processes(procs, grace=5.0):
    """
    Stop every Popen: SIGINT, then SIGTERM and SIGKILL if it does not exit in time.

    For bare Popens (``start_node``); a ProcessGroup stops its own children.
    """
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(0.02)
    for p in procs:
        p.wait()


def merge_records(sim, ctl, dt):
    """Return the Episode from arm_sim's and controller's npz records (row k = tick k)."""
    rows = sim['rows']
    n = len(rows)
    crow = ctl['rows']
    if len(crow) < n:
        raise RuntimeError(f'the controller recorded {len(crow)} ticks, arm_sim {n}')
    crow = crow[:n]
    wall = float(sim['wall_s'])
    compute_ns = np.nan_to_num(crow[:, 8], nan=-1).astype(np.int64)  # -1: tick not answered
    return Episode(dt, rows[:, 0].copy(), rows[:, 1:3].copy(), rows[:, 3:5].copy(),
                   rows[:, 5:7].copy(), crow[:, 0:2].copy(), crow[:, 2:4].copy(),
                   crow[:, 4:6].copy(), compute_ns, wall, None,
                   {'ticks_per_second': n / wall if wall > 0 else None,
                    'sim_counters': json.loads(str(sim['counters'])),
                    'controller_counters': json.loads(str(ctl['counters'])),
                    'controller_tau': crow[:, 6:8].copy(), 'mode': str(sim['mode']),
                    'realtime': sim['realtime'].copy(), 'sim_times': sim['times'].copy(),
                    'arrivals': sim['arrivals'].copy(), 'controller_sent': crow[:, 9].copy()})


def _tail_lines(child, n=40):
    return '\n'.join(list(child.tail)[-n:])


def bag_plan(ctl_params, bag_topics=None):
    """
    Return (topics to record, topics the start gate waits for) for a run's bag.

    Recorded: ``bag_topics``, or every topic of :data:`GRAPH_TOPICS`; the recorder takes the
    ones that appear (``/ddpg/actor_weights`` only when a trainer publishes it).  The gate
    holds the loop topics that this run's nodes will publish (the controller's
    ``/reference`` and ``~/state`` unless turned off, ``/ddpg/transitions`` with
    ``learn_online``); the latched ``/arm_sim/done`` needs no gate.
    """
    published = ['/joint_states', '/clock', '/effort_controller/commands']
    if ctl_params.get('publish_reference', True):
        published.append('/reference')
    if ctl_params.get('publish_state', True):
        published.append('/controller/state')
    if ctl_params.get('learn_online', False):
        published.append('/ddpg/transitions')
    topics = list(bag_topics) if bag_topics else list(GRAPH_TOPICS)
    topics = ['/' + t.lstrip('/') for t in topics]
    return topics, [t for t in published if t in topics]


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
        Topics to record (default :data:`GRAPH_TOPICS`, those that exist).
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
    gains = typed_gains(law_name, gains)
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
        params[recorder_name] = {'ros__parameters': {'output': bag_output, 'topics': topics}}
        sim_params['start_requires_subscribers'] = [f'{t}@{recorder_name}' for t in gated]
        # Deep publisher histories: a recorder that falls behind for a moment loses nothing.
        sim_params['publisher_depth'] = RECORD_PUBLISHER_DEPTH
        ctl_params.setdefault('publisher_depth', RECORD_PUBLISHER_DEPTH)
    sim_params.update(extra_sim_params or {})
    params['arm_sim'] = {'ros__parameters': sim_params}
    params['controller'] = {'ros__parameters': ctl_params}
    params_file = os.path.join(work, 'params.yaml')
    with open(params_file, 'w', encoding='utf-8') as f:
        yaml.safe_dump(params, f)
    group = ProcessGroup(output=None, log_dir=work, sigint_timeout=5.0, sigterm_timeout=5.0,
                         tail_lines=200)
    order = (['recorder'] if recorder_name else []) + ['controller', 'arm_sim']
    if composed:
        order = ['composed']
    try:
        for node in order:
            argv, env = node_command(node)
            ros_args = ['--ros-args', '--params-file', params_file]
            if node == 'recorder':
                ros_args += ['-r', f'__node:={recorder_name}']
            elif node == 'composed':
                argv = argv + ([] if composed is True else list(composed))
                if recorder_name:
                    argv = argv + ['--record']
                    ros_args += ['-r', f'recorder:__node:={recorder_name}']
            group.start(node, argv + ros_args, env=ros_environment(env), inherit_env=False)
        loop = [group.get(node) for node in order if node != 'recorder']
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
            finish_recorder(group, group.get('recorder'), bag_output)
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
