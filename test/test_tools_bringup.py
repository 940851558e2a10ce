"""The procs module (dummy children) and bringup (dry runs and short real graphs)."""

import io
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import time

# A private DDS world per test run (conftest.py does the same; kept for running this alone).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

from nnftsmc_ros.harness.procs import describe_returncode, ProcessGroup  # noqa: E402
from nnftsmc_ros.learning.compensator import default_checkpoint_path  # noqa: E402
from nnftsmc_ros.tools import bringup  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
NODES_PRESENT = all((REPO / 'nnftsmc_ros' / 'nodes' / f'{n}.py').is_file()
                    for n in ('arm_sim', 'controller', 'recorder'))

# A dummy child: prints 'ready', then its reaction to SIGINT / SIGTERM as configured.
DUMMY = textwrap.dedent("""
    import signal, subprocess, sys, time
    mode = sys.argv[1]
    if mode in ('stubborn', 'deaf'):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if mode == 'deaf':
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if mode == 'parent':
        grandchild = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
        print('grandchild', grandchild.pid, flush=True)
    if mode == 'fail':
        print('about to fail', flush=True)
        sys.exit(3)
    print('ready', mode, flush=True)
    sys.stderr.write('to stderr\\n')
    try:
        while True:
            time.sleep(0.05)
    except KeyboardInterrupt:
        print('interrupted', flush=True)
""")


def pid_alive(pid):
    """Return whether a process exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as handle:
            return handle.read().split(')')[-1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def wait_until(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def dummy(mode):
    return [sys.executable, '-c', DUMMY, mode]


def test_procs_prefix_output_and_escalate(tmp_path):
    out = io.StringIO()
    group = ProcessGroup(output=out, log_dir=str(tmp_path / 'logs'), sigint_timeout=0.5,
                         sigterm_timeout=0.5)
    try:
        children = {m: group.start(m, dummy(m), env={'DUMMY_VAR': '1'})
                    for m in ('polite', 'stubborn', 'deaf', 'parent')}
        assert wait_until(lambda: all(any(line.startswith('ready') for line in c.tail)
                                      for c in children.values()), 10)
        grandchild = int(next(line for line in children['parent'].tail
                              if line.startswith('grandchild')).split()[1])
        assert pid_alive(grandchild)
        with pytest.raises(ValueError):
            group.start('polite', dummy('polite'))
        assert group.wait_any(timeout=0.2) is None
        start = time.monotonic()
        codes = group.stop_all()
        elapsed = time.monotonic() - start
    finally:
        group.stop_all(0.1, 0.1)
    assert codes['polite'] == 0  # KeyboardInterrupt caught, normal exit
    assert codes['stubborn'] == -signal.SIGTERM
    assert codes['deaf'] == -signal.SIGKILL
    assert codes['parent'] == 0
    assert 0.9 < elapsed < 5.0  # waited through both timeouts, not longer than needed
    assert wait_until(lambda: not pid_alive(grandchild), 3)
    assert not any(pid_alive(c.pid) for c in children.values())
    text = out.getvalue()
    assert '[polite] ready polite' in text and '[polite] interrupted' in text
    assert '[deaf] to stderr' in text  # stderr merged and prefixed
    assert (tmp_path / 'logs' / 'stubborn.log').read_text().startswith('ready stubborn')
    assert describe_returncode(codes['deaf']) == 'killed by SIGKILL'
    assert describe_returncode(3) == 'exit code 3' and describe_returncode(None) == 'running'
    assert group.stop_all() == codes  # idempotent


def test_procs_wait_any_reports_the_child_that_died():
    with ProcessGroup(output=None, sigint_timeout=2.0) as group:
        group.start('ok', dummy('polite'))
        group.start('bad', dummy('fail'))
        first = group.wait_any(timeout=10)
        assert first is not None and first.name == 'bad' and first.returncode == 3
        assert 'about to fail' in first.tail
        assert group.get('ok').running()
    assert not group.get('ok').running()


def test_procs_children_die_with_a_killed_parent():
    parent = subprocess.Popen(
        [sys.executable, '-c', textwrap.dedent(f"""
            import sys, time
            sys.path.insert(0, {str(REPO)!r})
            from nnftsmc_ros.harness.procs import ProcessGroup
            group = ProcessGroup(output=None)
            child = group.start('sleeper', [sys.executable, '-c', 'import time; time.sleep(60)'])
            print(child.pid, flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(parent.stdout.readline())
        assert pid_alive(child)
        parent.kill()
        parent.wait(5)
        assert wait_until(lambda: not pid_alive(child), 5)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if child is not None and pid_alive(child):
            os.kill(child, signal.SIGKILL)


# ------------------------------------------------------------------------------ bringup


def test_bringup_dry_run_plans_commands(capsys, tmp_path):
    scenario = tmp_path / 's.yaml'
    scenario.write_text('name: x\n')
    assert bringup.main(['--dry-run', '--law', 'tsmc', '--mode', 'realtime', '--record',
                         '--output', str(tmp_path / 'bag'), '--scenario', str(scenario),
                         '--param', 'controller:qos_depth:=3', '--no-trainer']) == 0
    lines = dict(line.split(': ', 1) for line in capsys.readouterr().out.splitlines())
    assert list(lines) == ['recorder', 'arm_sim', 'controller']
    assert '--params-file' in lines['arm_sim'] and 'arm_sim.yaml' in lines['arm_sim']
    assert 'mode:=realtime' in lines['arm_sim']
    assert f'scenario_file:={scenario}' in lines['arm_sim']
    assert lines['controller'].endswith('-p control_law:=tsmc -p scenario_file:='
                                        f'{scenario} -p publisher_depth:=1000 -p qos_depth:=3')
    # --record: arm_sim's start gate waits for the recorder (the bag starts at tick 0), and
    # for the episode report's subscriptions to /joint_states (it follows the ticks to the
    # end tick) and to ~/done (once it follows ~/state).
    assert ('start_requires_subscribers:=[/joint_states@recorder, /clock@recorder, '
            '/effort_controller/commands@recorder, /reference@recorder, '
            '/controller/state@recorder, /joint_states@bringup_monitor, '
            '/arm_sim/done@bringup_monitor]') in lines['arm_sim']
    assert 'start_gate_timeout:=15.0' in lines['arm_sim']
    assert f'output:={tmp_path / "bag"}' in lines['recorder']
    assert bringup.main(['--dry-run', '--no-report']) == 0  # no report: no gate
    assert 'start_requires_subscribers' not in capsys.readouterr().out
    # The defaults: ddpg_nnftsmc with the shipped checkpoint, no trainer (nothing feeds it).
    assert bringup.main(['--dry-run']) == 0
    lines = dict(line.split(': ', 1) for line in capsys.readouterr().out.splitlines())
    assert list(lines) == ['arm_sim', 'controller']
    shipped = default_checkpoint_path()
    assert shipped and f'-p control_law:=ddpg_nnftsmc -p checkpoint:={shipped}' \
        in lines['controller']
    # learn_online (flag or --param): a trainer, starting from the controller's actors.
    # The two give the same nodes with the same parameters (so the end-to-end test below
    # runs one of them): only their order and checkpoint_out's time stamp differ.
    plans = []
    for extra in (['--learn-online'], ['--param', 'controller:learn_online:=true']):
        assert bringup.main(['--dry-run'] + extra) == 0
        lines = dict(line.split(': ', 1) for line in capsys.readouterr().out.splitlines())
        assert list(lines) == ['arm_sim', 'controller', 'trainer'], extra
        assert 'learn_online:=true' in lines['controller']
        assert f'checkpoint_in:={shipped}' in lines['trainer']
        plans.append({name: sorted(re.sub(r'learn_online_[\d_-]+\.npz', 'learn_online.npz',
                                          line).split()) for name, line in lines.items()})
    assert plans[0] == plans[1], plans
    assert bringup.main(['--dry-run', '--learn-online', '--no-trainer']) == 0
    assert 'trainer: ' not in capsys.readouterr().out
    assert bringup.main(['--dry-run', '--checkpoint', 'none']) == 0
    assert 'checkpoint:=' not in capsys.readouterr().out
    config = bringup.find_config_dir()
    assert config is not None and os.path.isfile(os.path.join(config, 'arm_sim.yaml'))
    with open(os.path.join(config, 'controller.yaml')) as handle:
        assert 'controller' in yaml.safe_load(handle)


def test_bringup_dry_run_defaults_under_runs_and_foxglove(capsys, tmp_path, monkeypatch):
    """A trainer's checkpoint_out and --record's bag default under runs/; --foxglove plans it."""
    monkeypatch.chdir(tmp_path)
    assert bringup.main(['--dry-run', '--learn-online', '--record', '--foxglove']) == 0
    lines = dict(line.split(': ', 1) for line in capsys.readouterr().out.splitlines())
    assert list(lines) == ['recorder', 'arm_sim', 'controller', 'trainer', 'foxglove_bridge']
    assert re.search(r'checkpoint_out:=' + re.escape(str(tmp_path / 'runs' / 'learn_online_'))
                     + r'\S+\.npz', lines['trainer'])
    assert f'output:={tmp_path / "runs" / "rosbag2_"}' in lines['recorder']
    assert lines['foxglove_bridge'].split()[0].endswith('foxglove_bridge')
    assert not (tmp_path / 'runs').exists()  # a dry run creates nothing
    assert bringup.main(['--dry-run', '--learn-online', '--checkpoint-out', 'x.npz']) == 0
    assert f'checkpoint_out:={tmp_path / "x.npz"}' in capsys.readouterr().out
    assert bringup.main(['--dry-run', '--learn-online', '--param',
                         'trainer:checkpoint_out:=/tmp/y.npz']) == 0
    assert capsys.readouterr().out.count('checkpoint_out:=') == 1


@pytest.mark.parametrize('args, message, code', [
    (['--checkpoint-out', 'x.npz'], '--checkpoint-out needs a trainer', 2),
    (['--param', 'controller:qos_depth=3'], 'node:name:=value', 2),
    (['--param', 'nobody:x:=1'], 'unknown node', 2),
    (['--output', 'x'], '--output needs --record', 2),
    (['--scenario', '/nonexistent.yaml'], 'does not exist', 1),  # a file: 1, as every verb
    (['--checkpoint', '/nonexistent.npz'], 'does not exist', 1),
    (['--episodes', '2'], '--episodes needs --loop', 2),
])
def test_bringup_refuses_bad_requests(args, message, code, capsys):
    assert bringup.main(['--dry-run'] + args) == code
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1 and err.startswith('bringup: error: ')


def run_bringup(args, tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.Popen([sys.executable, '-m', 'nnftsmc_ros.tools.bringup'] + args,
                            env=env, cwd=str(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def child_pids(text):
    return [int(line.split('(pid ')[1].rstrip(')')) for line in text.splitlines()
            if line.startswith('[bringup] started')]


def stop_bringup(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def bringup_to_end(args, tmp_path, timeout):
    """Run bringup with ``args`` until it exits (``timeout`` s); return (proc, output)."""
    proc = run_bringup(args, tmp_path)
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        stop_bringup(proc)
    return proc, out


def sigint_bringup_after(proc, prefix, timeout, stop_timeout):
    """
    Read ``proc``'s lines until one starts with ``prefix``, then SIGINT it; return its output.

    Fails when no such line came within ``timeout`` s (or the output ended); waits
    ``stop_timeout`` s for the exit.  Stops ``proc`` also on failure.
    """
    lines = []
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith(prefix):
                break
        assert any(line.startswith(prefix) for line in lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=stop_timeout)
    finally:
        stop_bringup(proc)
    return ''.join(lines) + out


def short_scenario(tmp_path, duration):
    data = yaml.safe_load((REPO / 'config' / 'scenarios' / 'paper_default.yaml').read_text())
    data['name'] = 'bringup_test'
    data['duration'] = duration
    path = tmp_path / 'short.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.skipif(not NODES_PRESENT, reason='arm_sim / controller / recorder not there yet')
def test_bringup_real_graph_runs_records_and_finishes(tmp_path):
    bag = tmp_path / 'bag'
    proc, out = bringup_to_end(['--no-trainer', '--law', 'nnftsmc', '--record', '--output',
                                str(bag), '--scenario', str(short_scenario(tmp_path, 0.5)),
                                '--param', 'arm_sim:exit_on_done:=true'], tmp_path, 40)
    assert proc.returncode == 0, out
    assert '[bringup] arm_sim finished (exit code 0)' in out
    assert '[arm_sim] [INFO]' in out and "scenario 'bringup_test'" in out
    assert '[controller] [INFO]' in out
    assert 'recorder: exit code 0, arm_sim: exit code 0, controller: exit code 0' in out
    assert not any(pid_alive(p) for p in child_pids(out))
    assert (bag / 'metadata.yaml').is_file()
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    # arm_sim's start gate waited for the recorder: complete from tick 0 (0.5 s: 501 ticks).
    for topic in ('/joint_states', '/clock', '/effort_controller/commands', '/reference',
                  '/controller/state'):
        assert counts.get(topic) == 501, (topic, counts)
    assert 'start gate met' in out


@pytest.mark.skipif(not NODES_PRESENT, reason='arm_sim / controller not there yet')
def test_bringup_sigint_stops_all_and_a_dead_node_is_named(tmp_path):
    proc = run_bringup(['--no-trainer', '--law', 'tsmc', '--mode', 'realtime'], tmp_path)
    out = sigint_bringup_after(proc, '[controller] [INFO]', 30, 20)
    assert proc.returncode == 130, out  # Ctrl-C, as a shell expects
    assert '[bringup] SIGINT: stopping all nodes' in out
    summary = next(line for line in out.splitlines() if 'all nodes stopped' in line)
    # Every node stopped on SIGINT, without the SIGTERM / SIGKILL escalation.  (Their own
    # exit status is the nodes' business: under load a node sometimes exits by SIGINT or
    # SIGABRT during shutdown; see the report.)
    assert 'arm_sim: ' in summary and 'controller: ' in summary, summary
    assert 'SIGTERM' not in summary and 'SIGKILL' not in summary, out
    assert not any(pid_alive(p) for p in child_pids(out))

    # A value bringup cannot check before the start (a bad law is refused by bringup itself,
    # test_tools_small_things): the controller dies at start.
    proc, out = bringup_to_end(['--no-trainer', '--param',
                                'controller:checkpoint:=/nonexistent.npz'], tmp_path, 30)
    assert proc.returncode == 1, out
    assert '[bringup] error: controller died (exit code' in out
    assert not any(pid_alive(p) for p in child_pids(out))


@pytest.mark.skipif(not NODES_PRESENT, reason='arm_sim / controller not there yet')
def test_bringup_default_loop_reports_each_episode_as_the_benchmark(tmp_path):
    """Defaults (ddpg_nnftsmc, shipped checkpoint), --loop: each episode's errors = headless."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.simulate import build_law, run_episode
    from nnftsmc_ros.learning.compensator import load_compensator
    path = short_scenario(tmp_path, 0.5)
    proc, out = bringup_to_end(['--scenario', str(path), '--loop', '--episodes', '2'],
                               tmp_path, 90)
    assert proc.returncode == 0, out
    assert 'Ctrl-C to stop' in out and 'trainer' not in out.split('[bringup] running')[0]
    assert 'WARNING' not in out  # the shipped checkpoint, not a = 0
    scenario = load_scenario(str(path))
    law = build_law(scenario, 'ddpg_nnftsmc',
                    compensator=load_compensator(default_checkpoint_path()))
    m = run_episode(scenario, law).metrics()
    expected = (f'E_s = {m["rms_position"][0]:.4f} / {m["rms_position"][1]:.4f} rad, '
                f'E_v = {m["rms_velocity"][0]:.4f} / {m["rms_velocity"][1]:.4f} rad/s '
                '(joint 1 / 2, eq. 34, 500 ticks)')
    for k in (1, 2):
        line = next(x for x in out.splitlines() if x.startswith(f'[bringup] episode {k} done'))
        assert expected in line, (line, expected)
    assert '[bringup] episode 2: reset arm_sim and controller' in out
    assert '2 episodes done (--episodes): stopping' in out
    assert not any(pid_alive(p) for p in child_pids(out))

    # --checkpoint none: said loudly, and the errors are those of a = 0.
    proc, out = bringup_to_end(['--scenario', str(path), '--checkpoint', 'none', '--loop',
                                '--episodes', '1'], tmp_path, 90)
    assert proc.returncode == 0, out
    assert 'WARNING: ddpg_nnftsmc runs WITHOUT a compensator checkpoint' in out
    m = run_episode(scenario, build_law(scenario, 'ddpg_nnftsmc')).metrics()
    assert f'E_s = {m["rms_position"][0]:.4f} / {m["rms_position"][1]:.4f} rad' in out
    assert 'mean |a| = 0.00 / 0.00 N m' in out


def test_installed_executables_run_without_sourcing(tmp_path):
    """lib/nnftsmc_ros/<exe> works with no PYTHONPATH (no PackageNotFoundError)."""
    exe_dir = REPO / 'install' / 'nnftsmc_ros' / 'lib' / 'nnftsmc_ros'
    if not exe_dir.is_dir():
        pytest.skip('not built')
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    for exe in ('nnftsmc', 'bringup', 'bag'):
        result = subprocess.run([str(exe_dir / exe), '--help'], env=env, cwd=str(tmp_path),
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, (exe, result.stderr[-2000:])
        assert 'usage' in result.stdout and 'Traceback' not in result.stderr
    result = subprocess.run([str(exe_dir / 'bag'), 'info', str(tmp_path / 'missing')], env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and 'does not exist' in result.stderr
    assert result.stderr.count('\n') == 1, result.stderr


@pytest.mark.skipif(not NODES_PRESENT, reason='arm_sim / controller not there yet')
def test_bringup_learn_online_says_what_it_loads_learns_and_saves(tmp_path):
    """
    --learn-online end to end: a trainer, episodes, Ctrl-C; it says what it loads, learns, saves.

    Issue 25 item 5: it says what it loads (path, short hash); the trainer's progress is
    logged, and the learned actors are saved under runs/ by default, so that Ctrl-C keeps
    them.  Ctrl-C stops every node without a traceback or escalation (``--param
    controller:learn_online:=true`` plans the same graph: the dry-run test above).
    """
    import hashlib
    from nnftsmc_ros.learning.compensator import load_checkpoint
    path = short_scenario(tmp_path, 0.5)
    shipped = default_checkpoint_path()
    proc = run_bringup(['--scenario', str(path), '--learn-online', '--loop',
                        '--sigint-timeout', '20'], tmp_path)
    lines = []
    try:
        end = time.monotonic() + 150
        while time.monotonic() < end and not (
                any('[trainer] [INFO]' in x and 'training started' in x for x in lines)
                and any(x.startswith('[bringup] episode 2 done') for x in lines)):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=40)
    finally:
        stop_bringup(proc)
    out = ''.join(lines) + out
    assert proc.returncode == 130, out  # Ctrl-C: 130, as every verb (issue 25 item 3)
    assert '[bringup] started trainer' in out
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    summary = next(x for x in out.splitlines() if 'all nodes stopped' in x)
    assert 'trainer: exit code 0' in summary and 'SIGTERM' not in summary, summary
    assert not any(pid_alive(p) for p in child_pids(out))
    with open(shipped, 'rb') as handle:
        digest = hashlib.sha256(handle.read()).hexdigest()[:12]
    assert f'[bringup] controller checkpoint: {shipped} (sha256 {digest})' in out, out
    assert f'checkpoint {shipped} (sha256 {digest})' in out  # the controller's own line
    saved = re.search(r'\[bringup\] the trainer saves the actors it publishes to (\S+) ', out)
    assert saved, out
    saved = saved.group(1)
    assert os.path.dirname(saved) == str(tmp_path / 'runs')
    assert re.fullmatch(r'learn_online_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d\.npz',
                        os.path.basename(saved))
    assert f'saves the published actors to {saved}' in out  # the trainer's own line
    progress = [x for x in out.splitlines() if '[trainer] [INFO]' in x and 'updates, +' in x]
    assert progress and 'transitions, +' in progress[0], out
    assert os.path.isfile(saved), out
    weights, _meta = load_checkpoint(saved)
    assert weights.version >= load_checkpoint(shipped)[0].version
