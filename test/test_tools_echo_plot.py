"""The echo and plot tools against live topics (private rclpy contexts) and against bags."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

# A private DDS world per test run (conftest.py does the same; kept for running this alone).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')

from nnftsmc_ros.bags import BagWriter  # noqa: E402
from nnftsmc_ros.tools import echo, plot  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter  # noqa: E402
from rosbags.typesys import get_typestore, Stores  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
import yaml  # noqa: E402

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
PREFIX = f'/tools_test_{os.getpid()}'
JS = 'sensor_msgs/msg/JointState'
FMA = 'std_msgs/msg/Float64MultiArray'
T0 = 1_700_000_000_000_000_000


class Publisher:
    """JointState (stamp = k * 10 ms, position [k, -1]) and Float64MultiArray [2k] at 50 Hz."""

    def __init__(self, name):
        """Start publishing in a private context, spun in a thread."""
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f'tools_test_pub_{name}', context=self.context)
        self.js_topic = f'{PREFIX}/{name}/joint_states'
        self.cmd_topic = f'{PREFIX}/{name}/cmd/data_out'
        self.js_pub = self.node.create_publisher(JointState, self.js_topic, 10)
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, self.cmd_topic, 10)
        self.k = 0
        self.node.create_timer(0.02, self._tick)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: B902 - context shut down under the executor
            pass

    def _tick(self):
        msg = JointState(name=['joint1', 'joint2'], position=[float(self.k), -1.0])
        msg.header.stamp.sec = (self.k * 10) // 1000
        msg.header.stamp.nanosec = ((self.k * 10) % 1000) * 1_000_000
        self.js_pub.publish(msg)
        self.cmd_pub.publish(Float64MultiArray(data=[2.0 * self.k, 0.5]))
        self.k += 1

    def close(self):
        """Stop spinning and shut the context down."""
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()
        self.thread.join(timeout=2.0)


@pytest.fixture
def publisher(request):
    pub = Publisher(request.node.name.split('[')[0].replace('test_', ''))
    try:
        yield pub
    finally:
        pub.close()


def documents(text):
    """Return the YAML documents ``echo`` printed ('---' separated)."""
    return [yaml.safe_load(d) for d in text.split('---\n') if d.strip()]


# -------------------------------------------------------------------------------- echo live

def test_echo_live_messages_and_fields(publisher, capsys):
    assert echo.main([publisher.js_topic, '--count', '3', '--timeout', '15']) == 0
    docs = documents(capsys.readouterr().out)
    assert len(docs) == 3
    for doc in docs:
        assert doc['name'] == ['joint1', 'joint2']
        assert doc['position'][1] == -1.0
        assert doc['velocity'] == [] and doc['header']['frame_id'] == ''
        assert doc['header']['stamp']['nanosec'] % 10_000_000 == 0
    ks = [d['position'][0] for d in docs]
    assert ks == sorted(ks) and len(set(ks)) == 3

    assert echo.main([publisher.js_topic, '--once', '--field', 'header.stamp.sec']) == 0
    docs = documents(capsys.readouterr().out)
    assert len(docs) == 1 and isinstance(docs[0], int)

    assert echo.main([publisher.cmd_topic, '--once', '--field', 'data[0]',
                      '--type', FMA]) == 0
    (value,) = documents(capsys.readouterr().out)
    assert value == pytest.approx(2.0 * round(value / 2.0)) and value >= 0


def test_echo_live_errors(publisher, capsys):
    assert echo.main([publisher.js_topic, '--once', '--field', 'header.stmp']) == 1
    err = capsys.readouterr().err
    assert "no field 'stmp'" in err and 'stamp, frame_id' in err
    start = time.monotonic()
    assert echo.main([f'{PREFIX}/never', '--timeout', '0.5']) == 1
    assert time.monotonic() - start < 5.0
    err = capsys.readouterr().err
    assert 'did not appear within 0.5 s' in err
    assert echo.main([publisher.js_topic, '--field', 'a..b']) == 1
    assert 'empty field name' in capsys.readouterr().err


def test_echo_process_stops_on_sigint_and_sigterm(publisher):
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    for sig in (signal.SIGINT, signal.SIGTERM):
        proc = subprocess.Popen(
            [sys.executable, '-m', 'nnftsmc_ros.tools.echo', publisher.js_topic, '--field',
             'position[0]'], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            first = proc.stdout.readline()  # blocks until the first message is printed
            assert first.strip() and float(first) >= 0
            proc.send_signal(sig)
            out, err = proc.communicate(timeout=10)
            assert proc.returncode == 130, err.decode()  # as a shell expects of Ctrl-C
            assert b'Traceback' not in err
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


# -------------------------------------------------------------------------------- plot live

def test_plot_live_writes_png(publisher, tmp_path, capsys):
    output = tmp_path / 'live.png'
    code = plot.main([f'{publisher.js_topic}/position[0]', f'{publisher.cmd_topic}/data',
                      '--duration', '1.5', '--timeout', '15', '--output', str(output)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert output.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    count = int(out.out.split('(')[1].split()[0])
    assert count >= 20  # two topics at 50 Hz for 1.5 s
    assert plot.main([f'{publisher.js_topic}/velocity[0]', '--duration', '0.5',
                      '--output', str(tmp_path / 'bad.png')]) == 1
    assert 'out of range' in capsys.readouterr().err


def test_plot_process_writes_what_it_has_on_sigint(publisher, tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED='1', MPLBACKEND='Agg',
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    env.pop('DISPLAY', None)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'nnftsmc_ros.tools.plot', f'{publisher.js_topic}/position[0]',
         '--duration', '60', '--timeout', '15'], cwd=str(tmp_path), env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert 'collecting for 60 s' in proc.stderr.readline()
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 130, err
        assert 'interrupted; writing what was collected' in err
        assert (tmp_path / 'runs' / 'plot.png').read_bytes()[:4] == b'\x89PNG'  # default
        assert int(out.split('(')[1].split()[0]) > 10
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_plot_live_view_draws_the_last_window():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    series = plot.Series([plot.Spec('/js/position', '/js', 'position')])
    for k in range(300):  # 3 s of sim-time stamps
        msg = JointState(position=[float(k), 2.0 * k])
        msg.header.stamp.sec = (k * 10) // 1000
        msg.header.stamp.nanosec = ((k * 10) % 1000) * 1_000_000
        series.add('/js', msg, 0.0)
    figure, axes = plt.subplots()
    try:
        plot.draw(axes, series, 'title', window=1.0)
        lines = {line.get_label(): line for line in axes.get_lines()}
        assert sorted(lines) == ['/js/position[0]', '/js/position[1]']
        xs = lines['/js/position[0]'].get_xdata()
        assert min(xs) >= 1.99 - 1e-9 and max(xs) == pytest.approx(2.99)
        assert axes.get_xlim() == pytest.approx((1.99, 2.99))
        assert list(lines['/js/position[1]'].get_ydata()) == [2.0 * k for k in range(199, 300)]
        plot.draw(axes, series, '', window=10.0)  # not yet 10 s of data: axis 0..10
        assert axes.get_xlim() == pytest.approx((0.0, 10.0))
        assert len(axes.get_lines()[0].get_xdata()) == 300
    finally:
        plt.close(figure)


# -------------------------------------------------------------------------------- bags

def rosbags_bag(path):
    """Write a bag with rosbags: /joint_states (stamps 0, 10, ... ms) and /reference."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types

    def state(i, offset):
        return types[JS](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](
                    sec=(i * 10) // 1000, nanosec=((i * 10) % 1000) * 1_000_000),
                frame_id=''),
            name=['joint1', 'joint2'], position=np.array([i * 0.1 + offset, -i * 0.1]),
            velocity=np.array([1.0, 2.0]), effort=np.array([], dtype=np.float64))

    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=store)
        ref = writer.add_connection('/reference', JS, typestore=store)
        for i in range(100):
            writer.write(js, T0 + i * 10_000_000, bytes(store.serialize_cdr(state(i, 0.0), JS)))
            writer.write(ref, T0 + i * 10_000_000 + 1,
                         bytes(store.serialize_cdr(state(i, 1.0), JS)))
    return path


def project_bag(path):
    """Write a bag with the project's BagWriter: Float64MultiArray, no header."""
    with BagWriter(str(path)) as writer:
        writer.add_topic('/controller/state', FMA)
        for i in range(50):
            writer.write('/controller/state',
                         serialize_message(Float64MultiArray(data=[float(i), 3.0])),
                         T0 + i * 20_000_000)
    return path


def test_echo_from_bags(tmp_path, capsys):
    bag = rosbags_bag(tmp_path / 'rb')
    assert echo.main(['/joint_states', '--bag', str(bag), '--field', 'position[0]']) == 0
    values = documents(capsys.readouterr().out)
    assert values == pytest.approx([i * 0.1 for i in range(100)])
    assert echo.main(['reference', '--bag', str(bag), '--count', '2']) == 0
    docs = documents(capsys.readouterr().out)
    assert len(docs) == 2 and docs[1]['position'] == pytest.approx([1.1, -0.1])
    assert docs[1]['header']['stamp'] == {'sec': 0, 'nanosec': 10_000_000}
    mcap = next(bag.glob('*.mcap'))
    assert echo.main(['/joint_states', '--bag', str(mcap), '--once', '--field',
                      'header.stamp']) == 0
    assert documents(capsys.readouterr().out) == [{'sec': 0, 'nanosec': 0}]
    assert echo.main(['/nope', '--bag', str(bag)]) == 1
    err = capsys.readouterr().err
    assert '/joint_states [sensor_msgs/msg/JointState]' in err and '/reference' in err
    assert echo.main(['/joint_states', '--bag', str(tmp_path / 'missing')]) == 1
    assert 'does not exist' in capsys.readouterr().err

    own = project_bag(tmp_path / 'own')
    assert echo.main(['/controller/state', '--bag', str(own), '--field', 'data']) == 0
    docs = documents(capsys.readouterr().out)
    assert docs == [[float(i), 3.0] for i in range(50)]


def test_plot_from_bags(tmp_path, capsys):
    bag = rosbags_bag(tmp_path / 'rb')
    args = plot.build_parser().parse_args(
        ['--bag', str(bag), '/joint_states/position[0]', '/reference/position'])
    series = plot.collect_bag(args)
    data = series.snapshot()
    assert sorted(data) == ['/joint_states/position[0]', '/reference/position[0]',
                            '/reference/position[1]']
    times, values = data['/joint_states/position[0]']
    # header stamps (sim time from 0) are the time axis, not the 2023 log times
    assert times == pytest.approx([i * 0.01 for i in range(100)])
    assert values == pytest.approx([i * 0.1 for i in range(100)])
    assert data['/reference/position[0]'][1] == pytest.approx([i * 0.1 + 1 for i in range(100)])
    assert series.xlabel() == 'time [s] (header.stamp)'

    output = tmp_path / 'bag.png'
    assert plot.main(['--bag', str(bag), '/joint_states/position[0]', '/reference/position[0]',
                      '-o', str(output)]) == 0
    assert output.read_bytes()[:4] == b'\x89PNG'
    assert '(200 messages)' in capsys.readouterr().out

    own = project_bag(tmp_path / 'own')
    args = plot.build_parser().parse_args(['--bag', str(own), '/controller/state/data[0]'])
    series = plot.collect_bag(args)
    times, values = series.snapshot()['/controller/state/data[0]']
    # no header: log time, shifted to start at 0
    assert times == pytest.approx([i * 0.02 for i in range(50)])
    assert values == [float(i) for i in range(50)]
    assert series.xlabel() == 'time [s] (receive / log time)'

    assert plot.main(['--bag', str(own), '/controller/state/dta', '-o',
                      str(tmp_path / 'x.png')]) == 1
    assert "no field 'dta'" in capsys.readouterr().err
    assert plot.main(['--bag', str(own), '/other/x', '-o', str(tmp_path / 'x.png')]) == 1
    assert 'known topic' in capsys.readouterr().err
    assert not (tmp_path / 'x.png').exists()
