"""
Run one scenario through the ROS graph: arm_sim and controller as two processes, lockstep.

``run_ros_episode`` starts the two nodes the way ``ros2 run`` would (the installed
executables ``install/nnftsmc_ros/lib/nnftsmc_ros/{arm_sim,controller}`` if present, else
``python -m nnftsmc_ros.nodes.<node>``) with a generated params file, lets them close the
loop over DDS in lockstep, and returns the same :class:`~nnftsmc_ros.core.simulate.Episode`
as the headless loop.  Each node writes its side of the run to an npz file when the run
ends (``record_file``, ``exit_on_done``): arm_sim the state and the applied torque,
controller the reference, s and the compute times, row k = tick k.  Every started process
is stopped on return, on error and on timeout.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from nnftsmc_ros.core.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.core.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.core.simulate import Episode
import numpy as np
import yaml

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
    """Start ``node`` with ``--ros-args --params-file params_file``; return the Popen."""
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
    """Stop every process: SIGINT, then SIGTERM and SIGKILL if it does not exit in time."""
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


def _tail(path, n=2000):
    try:
        with open(path, 'rb') as f:
            return f.read()[-n:].decode(errors='replace')
    except OSError:
        return ''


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


def run_ros_episode(scenario_path, law_name, gains=None, extra_controller_params=None,
                    timeout=120.0, extra_sim_params=None, workdir=None):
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

    Returns
    -------
    Episode
        The time series; ``wall_s`` is arm_sim's time from state 0 to the end of the run,
        ``extra['ticks_per_second']`` the lockstep rate.

    """
    scenario_path = os.path.abspath(scenario_path or default_scenario_path())
    scenario = load_scenario(scenario_path)
    gains = typed_gains(law_name, gains)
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
    sim_params.update(extra_sim_params or {})
    ctl_params = {'scenario_file': scenario_path, 'control_law': law_name,
                  'record_file': ctl_rec, 'exit_on_done': True}
    if gains:
        ctl_params[law_name] = gains
    ctl_params.update(extra_controller_params or {})
    params_file = os.path.join(work, 'params.yaml')
    with open(params_file, 'w', encoding='utf-8') as f:
        yaml.safe_dump({'arm_sim': {'ros__parameters': sim_params},
                        'controller': {'ros__parameters': ctl_params}}, f)
    procs = []
    logs = {'controller': os.path.join(work, 'controller.log'),
            'arm_sim': os.path.join(work, 'arm_sim.log')}
    try:
        for node in ('controller', 'arm_sim'):
            procs.append(start_node(node, params_file, logs[node]))
        deadline = time.monotonic() + timeout
        while any(p.poll() is None for p in procs):
            for node, p in zip(('controller', 'arm_sim'), procs):
                if p.poll() not in (None, 0):
                    raise RuntimeError(f'{node} exited with {p.returncode}:\n'
                                       + _tail(logs[node]))
            if time.monotonic() > deadline:
                raise TimeoutError(f'{law_name} on {scenario.name} over ROS did not finish in '
                                   f'{timeout} s; arm_sim log:\n' + _tail(logs['arm_sim']))
            time.sleep(0.02)
        for node, p in zip(('controller', 'arm_sim'), procs):
            if p.returncode != 0:
                raise RuntimeError(f'{node} exited with {p.returncode}:\n' + _tail(logs[node]))
        for path in (sim_rec, ctl_rec):
            if not os.path.exists(path):
                raise RuntimeError(f'{path} was not written; logs:\n' + _tail(logs['arm_sim'])
                                   + _tail(logs['controller']))
        with np.load(sim_rec) as sim, np.load(ctl_rec) as ctl:
            return merge_records(sim, ctl, scenario.dt)
    finally:
        stop_processes(procs)
        if tmp is not None:
            tmp.cleanup()
