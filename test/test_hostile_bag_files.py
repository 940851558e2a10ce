"""
Files a user may be handed (issue 24 cases 2, 4, 5, 6, 7, 11), tried from the outside.

Each test crafts a file (FIFO, symlink, compression bomb, sparse stamps, hostile YAML, a
2 GiB record length, an invalid type name) and runs the installed tool or node on it as a
subprocess: it must finish in bounded time and memory, say what it refused in one line and
print no traceback.  ``train_from_bags`` runs once on the bags of cases 4, 5 and 6 together
(the ``offline_training`` fixture: one torch start instead of four).
"""

import os
import subprocess
import time

from hostile_bag_utils import (bomb_file, joint_state, JS, js_schema, MAGIC, run_measured,
                               state_bag, T0, tool, write_mcap)
from mcap.reader import make_reader
from nnftsmc_ros.bags import BagReader, reindex
import pytest
from test_tools_bringup import stop_bringup
import yaml

pytestmark = pytest.mark.processes

GIB = 1 << 30
#: The goal's bounds for any file under 10 MB: 1 GB of memory, 30 s.  The time is the
#: child's CPU time (wall time on this shared 2-core machine also counts the others' load);
#: the wall time only has to end: the timeout of each run.
MAX_RSS = 1_000_000_000
MAX_SECONDS = 30.0


def assert_clean(result, what):
    """Check that the run ended by itself, within the bounds, without a traceback."""
    text = result['out'] + result['err']
    assert result['rc'] is not None, f'{what}: still running after {result["seconds"]:.0f} s'
    assert 'Traceback' not in text, f'{what}: {text[-2000:]}'
    assert result['cpu'] < MAX_SECONDS, (what, result['cpu'], result['seconds'])
    assert result['rss'] < MAX_RSS, (what, result['rss'])
    return text


def episode_bag(folder):
    """Write a 0.6 s headless NTSMC run as a bag (states, commands, references)."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.bags.dataset import write_episode_bag
    from nnftsmc_ros.control.simulate import build_law, run_episode
    scenario = load_scenario()
    episode = run_episode(scenario, build_law(scenario, 'ntsmc'), steps=600)
    write_episode_bag(str(folder), episode)
    return str(folder)


def node(name, *params):
    """Return the argv of a node program with ``-p`` parameters."""
    from nnftsmc_ros.harness.launch import node_command
    argv, _ = node_command(name)
    out = list(argv) + ['--ros-args']
    for p in params:
        out += ['-p', p]
    return out


TRAIN = ('--warm-updates', '20', '--ddpg-updates', '0')
#: The sparse-stamp cases: stamps 0 and this many seconds (20,000 s, or 2^31 s).
SPARSE_SECONDS = (20_000, 2**31 - 1)


def sparse_bag(folder, sec):
    """Write a bag of 300 states at 0 s and 300 at ``sec`` s; return its folder."""
    stamps = [(0, k * 1_000_000) for k in range(300)] + [(sec, k * 1_000_000)
                                                         for k in range(300)]
    return os.path.dirname(state_bag(folder, stamps))


@pytest.fixture(scope='module')
def offline_training(tmp_path_factory):
    """
    Run train_from_bags once on every hostile bag of this module; return the bags and run.

    The bags: an episode with a FIFO ``run_1.mcap`` (case 4), the two sparse-stamp bags
    (case 5) and a bag whose metadata.yaml holds the 5 KB qos string (case 6).  One process
    reads them all (one torch start instead of four): it has to stay within the bounds of
    one file for all of them, and print each bag's own report line.
    """
    tmp = tmp_path_factory.mktemp('offline')
    fifo = episode_bag(tmp / 'fifo_run')
    os.mkfifo(os.path.join(fifo, 'run_1.mcap'))
    bags = {'fifo': fifo}
    for sec in SPARSE_SECONDS:
        bags[sec] = sparse_bag(tmp / f'sparse_{sec}', sec)
    qos = os.path.dirname(state_bag(tmp / 'qos_string',
                                    [(0, k * 1_000_000) for k in range(600)]))
    with open(os.path.join(qos, 'metadata.yaml'), 'w') as handle:
        handle.write(_metadata_cases(qos)['qos string'])
    bags['qos string'] = qos
    output = tmp / 'c.npz'
    result = run_measured(tool('train_from_bags', *bags.values(), '--output', output, *TRAIN),
                          timeout=180.0)
    return {'bags': bags, 'result': result, 'output': output}


def bag_report(training, key):
    """Check the shared training run; return the report line of bag ``key``."""
    result, bag = training['result'], training['bags'][key]
    text = assert_clean(result, 'train_from_bags')
    assert result['rc'] == 0 and training['output'].exists(), result['err'][-1500:]
    lines = [line for line in text.splitlines() if line.startswith(f'{bag}: ')]
    assert len(lines) == 1, (key, text[-3000:])
    return lines[0]


# --------------------------------------------------------------------------------- case 4
def test_a_fifo_in_the_bag_is_refused_by_every_tool(tmp_path, offline_training):
    """A FIFO named *.mcap: info, repair, train_from_bags and the player refuse it at once."""
    bag = offline_training['bags']['fifo']
    line = bag_report(offline_training, 'fifo')
    assert 'run_1.mcap' in line and 'FIFO' in line, line
    runs = {
        'info': tool('bag', 'info', bag),
        'repair': tool('bag', 'repair', bag, tmp_path / 'fixed'),
        'player': node('player', f'bag:={bag}', 'rate:=20.0'),
    }
    for what, argv in runs.items():
        result = run_measured(argv, timeout=90.0)
        text = assert_clean(result, what)
        assert 'run_1.mcap' in text and 'FIFO' in text, (what, text[-1500:])
    assert len(list(BagReader(str(tmp_path / 'fixed')).messages())) == 1800
    # A FIFO as the bag itself, or as metadata.yaml, is refused the same way.
    fifo = tmp_path / 'lone.mcap'
    os.mkfifo(fifo)
    result = run_measured(tool('bag', 'info', fifo), timeout=60.0)
    assert result['rc'] == 1 and 'FIFO' in assert_clean(result, 'info fifo')
    os.remove(os.path.join(bag, 'metadata.yaml'))
    os.mkfifo(os.path.join(bag, 'metadata.yaml'))
    result = run_measured(tool('bag', 'info', bag), timeout=60.0)
    assert 'messages: 1800' in assert_clean(result, 'info fifo metadata')


def test_a_symlink_leaving_the_bag_is_not_followed(tmp_path):
    """A *.mcap link to a file outside the bag, or a listed path through it, is not read."""
    bag = episode_bag(tmp_path / 'run')
    outside = tmp_path / 'elsewhere'
    outside.mkdir()
    secret = write_mcap(outside / 'secret.mcap', [('/outside', JS, js_schema())],
                        [(0, T0, joint_state(0, 0))])
    os.symlink(secret, os.path.join(bag, 'run_1.mcap'))
    result = run_measured(tool('bag', 'info', bag), timeout=60.0)
    text = assert_clean(result, 'info')
    assert '/outside' not in text and 'leaves the folder' in text and 'messages: 1800' in text
    result = run_measured(tool('bag', 'repair', bag, tmp_path / 'fixed'), timeout=60.0)
    assert_clean(result, 'repair')
    topics = {m.topic for m in BagReader(str(tmp_path / 'fixed')).messages()}
    assert '/outside' not in topics and '/joint_states' in topics


def test_a_compression_bomb_costs_bounded_memory_and_time(tmp_path):
    """A zstd chunk inflating to 2 GiB (declared, or hidden behind a small declared size)."""
    for name, declared in (('honest', 2 * GIB), ('lying', 1 << 20)):
        path = bomb_file(tmp_path / f'{name}.mcap', declared, 2 * GIB)
        assert os.path.getsize(path) < 200_000
        result = run_measured(tool('bag', 'info', path), timeout=120.0)
        text = assert_clean(result, name)
        assert result['rc'] == 2 and 'read 1 messages' in text, text[-1500:]
        assert '1 corrupt chunk' in text


@pytest.mark.parametrize('start', [0, 1])
def test_the_player_does_not_sleep_for_a_bad_starting_time(tmp_path, start):
    """starting_time 0 (or 1 ns) in metadata.yaml: the player plays the bag and exits."""
    bag = state_bag(tmp_path / 'run', [(0, k * 1_000_000) for k in range(50)])
    bag = os.path.dirname(bag)
    reindex(bag)
    meta = os.path.join(bag, 'metadata.yaml')
    with open(meta) as handle:
        info = yaml.safe_load(handle)
    info['rosbag2_bagfile_information']['starting_time']['nanoseconds_since_epoch'] = start
    with open(meta, 'w') as handle:
        yaml.safe_dump(info, handle)
    result = run_measured(node('player', f'bag:={bag}'), timeout=60.0)
    text = assert_clean(result, 'player')
    assert result['rc'] == 0 and 'played 100 messages' in text, text[-1500:]


# --------------------------------------------------------------------------------- case 5
@pytest.mark.parametrize('sec', SPARSE_SECONDS)
def test_sparse_stamps_do_not_allocate_their_span(tmp_path, offline_training, sec):
    """Stamps 0 and 20,000 s (or 2^31 s): train_from_bags and the trainer stay small."""
    bag = offline_training['bags'][sec]
    assert sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag)) < 100_000
    assert 'transitions=597' in bag_report(offline_training, sec)
    if sec != 20_000:
        return
    # The trainer node's ``bags`` parameter reads them the same way (then runs until SIGINT).
    log = tmp_path / 'trainer.log'
    with open(log, 'wb') as out:
        proc = subprocess.Popen(node('trainer', f'bags:=[{bag}]',
                                     f'weights_key_file:={tmp_path / "key"}'),
                                stdout=out, stderr=subprocess.STDOUT,
                                env=dict(os.environ, OMP_NUM_THREADS='1'))
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and proc.poll() is None:
            if b'bag: ' in log.read_bytes():
                break
            time.sleep(0.2)
        text = log.read_text(errors='replace')
        assert 'Traceback' not in text and 'bag: ' in text, text[-2000:]
        assert 'transitions=597' in text, text[-2000:]
    finally:
        stop_bringup(proc)  # SIGINT, SIGKILL after 15 s


# --------------------------------------------------------------------------------- case 6
def _metadata_cases(bag):
    reindex(bag)
    with open(os.path.join(bag, 'metadata.yaml')) as handle:
        good = handle.read()
    info = yaml.safe_load(good)
    topic = info['rosbag2_bagfile_information']['topics_with_message_count'][0]
    topic['topic_metadata']['offered_qos_profiles'] = '[' * 5000  # a string: parsed again
    as_string = yaml.safe_dump(info)
    as_flow = good.replace('offered_qos_profiles:', 'offered_qos_profiles: ' + '[' * 5000
                           + '\n    x:', 1)
    deep = ('rosbag2_bagfile_information:\n  custom_data: ' + '[' * 20000 + ']' * 20000
            + '\n')
    alias = good + 'extra: &a [' + ', '.join(['x'] * 50) + ']\nmore: [' + ', '.join(
        ['*a'] * 5000) + ']\n'
    return {'qos string': as_string, 'qos flow': as_flow, 'deep': deep, 'alias': alias}


def test_hostile_metadata_yaml_falls_back_to_the_files(tmp_path, offline_training):
    """A 5 KB offered_qos_profiles of '[', deep nesting or aliases: read from the .mcap."""
    stamps = [(0, k * 1_000_000) for k in range(600)]
    bag = os.path.dirname(state_bag(tmp_path / 'run', stamps))
    for name, text in _metadata_cases(bag).items():
        with open(os.path.join(bag, 'metadata.yaml'), 'w') as handle:
            handle.write(text)
        result = run_measured(tool('bag', 'info', bag), timeout=60.0)
        out = assert_clean(result, f'info, {name}')
        assert 'messages: 1200' in out, (name, out[-1500:])
    # The qos string is the one the topic list parses again (train, player): the shared
    # train_from_bags run read that bag whole.
    assert 'transitions=599' in bag_report(offline_training, 'qos string')


# --------------------------------------------------------------------------------- case 7
def _chunks(path):
    with open(path, 'rb') as handle:
        return [(c.chunk_start_offset, c.message_end_time)
                for c in make_reader(handle).get_summary().chunk_indexes]


def test_a_2_gib_record_length_loses_only_that_record(tmp_path):
    """A chunk (or the header) declaring 2 GiB: later chunks are read, and repaired."""
    stamps = [(0, k * 1_000_000) for k in range(1500)]
    path = state_bag(tmp_path / 'run', stamps)
    chunks = _chunks(path)
    assert len(chunks) > 20
    data = open(path, 'rb').read()
    cases = {'third chunk': chunks[2][0], 'header': len(MAGIC)}
    for name, offset in cases.items():
        bad = bytearray(data)
        bad[offset + 1:offset + 9] = (2**31).to_bytes(8, 'little')
        folder = tmp_path / name.replace(' ', '_')
        folder.mkdir()
        (folder / 'b_0.mcap').write_bytes(bytes(bad))
        result = run_measured(tool('bag', 'info', folder), timeout=60.0)
        text = assert_clean(result, f'info, {name}')
        count = int(text.split('messages:')[1].split()[0])
        if name == 'header':
            assert count == 3000, text
        else:
            assert 3000 - 200 < count < 3000, text
        assert 'corrupt record' in text and 'resumed at byte' in text, text[-1500:]
        out = tmp_path / f'fixed_{folder.name}'
        result = run_measured(tool('bag', 'repair', folder, out), timeout=60.0)
        assert_clean(result, f'repair, {name}')
        assert len(list(BagReader(str(out)).messages())) == count


# -------------------------------------------------------------------------------- case 11
def test_repair_keeps_the_good_channels_of_a_bag_with_an_invalid_type(tmp_path):
    """One channel typed with a 5,000-character invalid name: the others are repaired."""
    text = js_schema()
    bad_type = 'x' * 5000
    folder = tmp_path / 'run'
    folder.mkdir()
    msgs = [(k % 2, T0 + k * 1000, joint_state(0, k)) for k in range(200)]
    write_mcap(folder / 'run_0.mcap', [('/good', JS, text), ('/bad', bad_type, text)], msgs)
    result = run_measured(tool('bag', 'repair', folder, tmp_path / 'fixed'), timeout=60.0)
    out = assert_clean(result, 'repair')
    assert result['rc'] == 2 and 'wrote' in out, out[-1500:]
    assert 'not copied' in out and 'characters)' in out
    assert max(len(line) for line in out.splitlines()) < 1000
    got = [m.topic for m in BagReader(str(tmp_path / 'fixed')).messages()]
    assert got == ['/good'] * 100


# --------------------------------------------------------------------------------- case 2
def test_a_checkpoint_fifo_or_stdin_is_refused_at_run_time(ros, tmp_path):
    """checkpoint:=/dev/stdin or a FIFO set at run time: refused in one line, never blocks."""
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from ros_graph_test_utils import Probe
    fifo = tmp_path / 'weights.npz'
    os.mkfifo(fifo)
    log = tmp_path / 'controller.log'
    with open(log, 'wb') as out:
        proc = subprocess.Popen(node('controller', 'control_law:=ddpg_nnftsmc',
                                     f'checkpoint:={default_checkpoint_path()}'),
                                stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT)
    try:
        probe = ros.add(Probe(ros.context))
        client = probe.create_client(SetParameters, '/controller/set_parameters')
        assert client.wait_for_service(timeout_sec=30.0), log.read_text()
        for path in ('/dev/stdin', str(fifo)):
            request = SetParameters.Request()
            request.parameters = [Parameter('checkpoint', value=path).to_parameter_msg()]
            future = client.call_async(request)
            assert ros.spin_until(future.done, timeout=15.0), f'{path}: no reply in 15 s'
            result = future.result().results[0]
            assert not result.successful and 'FIFO' in result.reason, result.reason
            assert '\n' not in result.reason
        assert ros.spin_until(lambda: probe.state_pub.get_subscription_count() >= 1, 10.0)
        for k in range(3):
            probe.state(k, (0.1, -0.05), (0.2, 0.4))
            assert ros.spin_until(lambda: len(probe.commands) > k, timeout=10.0), \
                log.read_text()[-2000:]
    finally:
        stop_bringup(proc)  # SIGINT, SIGKILL after 15 s
        proc.stdin.close()
    assert 'Traceback' not in log.read_text()
