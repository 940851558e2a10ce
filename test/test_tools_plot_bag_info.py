"""``plot``'s time base, y-labels and subplots, and ``bag info``'s output, on a lockstep bag."""

import os

os.environ.setdefault('MPLBACKEND', 'Agg')

from nnftsmc_ros.bags import BagWriter  # noqa: E402
from nnftsmc_ros.tools import bag as bag_tool, plot  # noqa: E402
import pytest  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

pytestmark = pytest.mark.ros

T0 = 1_700_000_000_123_456_789  # 2023-11-14T22:13:20.123456789Z
N = 50
WALL = 5_000_000  # ns of log time per tick: the lockstep graph runs at 1/5 of real time
SIM = 1_000_000  # ns of sim time per tick (dt = 1 ms)


def lockstep_bag(path):
    """
    Write a lockstep bag of N ticks; return its path.

    Tick k at log time T0 + 5k ms: /clock = k ms, /joint_states (stamp k ms, effort = the
    torque of tick k - 1), then 1 ms later the command tau_k = 10 + k (no header).
    """
    with BagWriter(str(path)) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        writer.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
        for k in range(N):
            log = T0 + k * WALL
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(k * SIM, 1_000_000_000)
            writer.write('/clock', serialize_message(clock), log)
            state = JointState(name=['joint1', 'joint2'], position=[0.1 * k, 0.0],
                               velocity=[1.0, 0.0], effort=[10.0 + k - 1, 0.0])
            state.header.stamp = clock.clock
            writer.write('/joint_states', serialize_message(state), log + 1000)
            command = Float64MultiArray(data=[10.0 + k, 0.0])
            writer.write('/effort_controller/commands', serialize_message(command),
                         log + 1_000_000)
    return str(path)


def _series(path, specs, *options):
    return plot.collect_bag(plot.build_parser().parse_args(['--bag', path, *specs, *options]))


TORQUES = ['/joint_states/effort[0]', '/effort_controller/commands/data[0]']


def test_receive_time_base_puts_every_line_on_log_time(tmp_path):
    path = lockstep_bag(tmp_path / 'b')
    series = _series(path, TORQUES, '--time', 'receive')
    data = series.snapshot()
    effort_t, effort = data['/joint_states/effort[0]']
    command_t, command = data['/effort_controller/commands/data[0]']
    assert effort_t == pytest.approx([k * 0.005 for k in range(N)], abs=1e-5)
    assert command_t == pytest.approx([k * 0.005 + 0.001 for k in range(N)], abs=1e-5)
    # the same torque: applied over tick k (effort of k + 1) and commanded at tick k
    assert effort[1:] == command[:-1]
    assert series.xlabel() == 'time [s] (receive / log time)'


@pytest.mark.parametrize('options', [(), ('--time', 'sim')])
def test_default_and_sim_put_every_line_on_sim_time(tmp_path, options):
    path = lockstep_bag(tmp_path / 'b')
    series = _series(path, TORQUES, *options)
    data = series.snapshot()
    effort_t, effort = data['/joint_states/effort[0]']
    command_t, command = data['/effort_controller/commands/data[0]']
    assert effort_t == pytest.approx([k * 0.001 for k in range(N)])
    assert command_t == pytest.approx(effort_t)  # each command answers the state of its tick
    assert effort[1:] == command[:-1]
    assert series.xlabel().startswith('sim time [s]')
    assert '/effort_controller/commands: the latest sim time' in series.xlabel()
    # from /clock when no plotted topic has a header
    only = _series(path, ['/effort_controller/commands/data[0]'], *options)
    times, values = only.snapshot()['/effort_controller/commands/data[0]']
    assert times == pytest.approx([k * 0.001 for k in range(N)])
    assert values == [10.0 + k for k in range(N)]
    # every topic with a header: header stamps (sim time, kept from 0)
    series = _series(path, ['/joint_states/position[0]'], *options)
    assert series.snapshot()['/joint_states/position[0]'][0] == pytest.approx(
        [k * 0.001 for k in range(N)])


def test_default_without_any_sim_time_uses_log_time(tmp_path):
    with BagWriter(str(tmp_path / 'c')) as writer:
        writer.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
        for k in range(5):
            writer.write('/effort_controller/commands',
                         serialize_message(Float64MultiArray(data=[float(k)])), T0 + k * WALL)
    series = _series(str(tmp_path / 'c'), ['/effort_controller/commands/data[0]'])
    times, _ = series.snapshot()['/effort_controller/commands/data[0]']
    assert times == pytest.approx([k * 0.005 for k in range(5)])
    assert series.xlabel() == 'time [s] (receive / log time)'


def test_header_time_base_refuses_a_topic_without_header(tmp_path, capsys):
    path = lockstep_bag(tmp_path / 'b')
    out = tmp_path / 'x.png'
    assert plot.main(['--bag', path, *TORQUES, '--time', 'header', '-o', str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'has no header.stamp' in err
    assert not out.exists()


def test_y_labels_name_field_and_unit_and_subplots_give_one_panel_per_line(tmp_path, capsys):
    import matplotlib.pyplot as plt
    path = lockstep_bag(tmp_path / 'b')
    series = _series(path, TORQUES)
    assert series.labels() == TORQUES  # the order of the specs
    assert series.ylabel(TORQUES) == 'effort, data [N m]'
    assert series.ylabel(['/joint_states/effort[0]']) == 'effort[0] [N m]'
    figure = plt.figure()
    try:
        axes = plot.draw_figure(figure, series, 'torques', subplots=True)
        assert len(axes) == 2
        assert [ax.get_ylabel() for ax in axes] == ['effort[0] [N m]', 'data[0] [N m]']
        assert [[line.get_label() for line in ax.get_lines()] for ax in axes] == [
            [TORQUES[0]], [TORQUES[1]]]
        assert [ax.get_title(loc='left') for ax in axes] == TORQUES
        # each line keeps the colour it has in the single panel
        assert [ax.get_lines()[0].get_color() for ax in axes] == ['C0', 'C1']
        assert axes[-1].get_xlabel().startswith('sim time [s]') and axes[0].get_xlabel() == ''
        single = plot.draw_figure(figure, series, 'torques')
        assert len(single) == 1 and len(single[0].get_lines()) == 2
        assert single[0].get_ylabel() == 'effort, data [N m]'
        assert [line.get_color() for line in single[0].get_lines()] == ['C0', 'C1']
        assert single[0].get_legend() is not None
    finally:
        plt.close(figure)
    out = tmp_path / 'sub.png'
    assert plot.main(['--bag', path, *TORQUES, '--subplots', '-o', str(out)]) == 0
    assert out.read_bytes()[:4] == b'\x89PNG'
    assert f'({2 * N} messages)' in capsys.readouterr().out


@pytest.mark.parametrize('topic, field, unit', [
    ('/joint_states', 'position[0]', 'rad'), ('/arm0/joint_states', 'velocity/1', 'rad/s'),
    ('/joint_states', 'effort', 'N m'), ('/reference', 'velocity[0]', 'rad/s'),
    ('/effort_controller/commands', 'data[1]', 'N m'), ('/controller/state', 'data[8]', 'N m'),
    ('/controller/state', 'data[4]', 'rad'), ('/controller/state', 'data[11]', 'us'),
    ('/controller/state', 'data[2]', ''), ('/controller/state', 'data[40]', ''),
    ('/joint_states', 'header.stamp.sec', 's'), ('/other', 'data[0]', '')])
def test_units_of_the_arm_topics(topic, field, unit):
    assert plot.unit_of(topic, field) == unit


def test_bag_info_iso_start_log_time_duration_counts_and_rates(tmp_path, capsys):
    path = lockstep_bag(tmp_path / 'b')
    assert bag_tool.main(['info', path]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert 'messages: 150' in lines
    assert f'start:    2023-11-14T22:13:20.123456789Z ({T0} ns)' in lines
    end = T0 + (N - 1) * WALL + 1_000_000
    assert f'end:      {bag_tool.iso_time(end)} ({end} ns)' in lines
    assert bag_tool.iso_time(end) == '2023-11-14T22:13:20.369456789Z'
    assert 'duration: 0.246 s (log time, first to last message)' in lines
    assert 'sim time: 0.000 .. 0.049 s (/clock), 0.049 s' in lines
    rows = {line.split()[0]: line.split()[1:] for line in lines if line.startswith('  /')}
    # 50 messages, 49 intervals of 5 ms each: 200 Hz of log time
    for topic, kind in (('/clock', 'rosgraph_msgs/msg/Clock'),
                        ('/joint_states', 'sensor_msgs/msg/JointState'),
                        ('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')):
        assert rows[topic] == [kind, '50', '200.0', 'Hz']
    assert bag_tool.rate_text(1, 5, 5) == 'n/a'
    assert bag_tool.clock_seconds(b'\x00\x01') is None


def looped_bag(path, episodes=3, ticks=20):
    """
    Write a bag of ``episodes`` lockstep episodes as ``bringup --loop`` records them.

    Sim time restarts at 0 each episode (stamps and /clock k ms, k < ``ticks``), log time
    goes on; /controller/state carries its layout names (k,t,...,e1_1,...) and e1_1 = k.
    """
    from nnftsmc_ros.control.step import STATE_LAYOUT
    from std_msgs.msg import MultiArrayDimension
    with BagWriter(str(path)) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        writer.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
        writer.add_topic('/controller/state', 'std_msgs/msg/Float64MultiArray')
        log = T0
        for _episode in range(episodes):
            for k in range(ticks):
                log += WALL
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(k * SIM, 1_000_000_000)
                writer.write('/clock', serialize_message(clock), log)
                state = JointState(name=['joint1', 'joint2'], position=[0.1 * k, 0.0],
                                   velocity=[0.0, 0.0], effort=[0.0, 0.0])
                state.header.stamp = clock.clock
                writer.write('/joint_states', serialize_message(state), log + 1000)
                writer.write('/effort_controller/commands',
                             serialize_message(Float64MultiArray(data=[1.0 * k, 0.0])),
                             log + 2000)
                row = Float64MultiArray(data=[0.0] * len(STATE_LAYOUT))
                row.data[STATE_LAYOUT.index('e1_1')] = float(k)
                row.layout.dim = [MultiArrayDimension(label=','.join(STATE_LAYOUT),
                                                      size=len(STATE_LAYOUT),
                                                      stride=len(STATE_LAYOUT))]
                writer.write('/controller/state', serialize_message(row), log + 3000)
    return str(path)


@pytest.mark.parametrize('options', [[], ['--time', 'sim']])
def test_plot_across_loop_resets_lays_episodes_end_to_end(tmp_path, options):
    """
    Sim time restarting per episode: episodes end to end, the line broken at each reset.

    No segment goes back in time (the diagonal from t = end to t = 0 of issue 25 item 7),
    every line shares the shift, and the resets are marked.
    """
    import math
    path = looped_bag(tmp_path / 'loop')
    series = _series(path, ['/joint_states/position[0]', '/effort_controller/commands/data[0]'],
                     *options)
    data = series.snapshot()
    for label, (times, values) in data.items():
        finite = [(t, v) for t, v in zip(times, values) if not math.isnan(v)]
        assert len(finite) == 60, label
        # within a drawn segment time never goes back; the breaks sit at the resets
        for (t0, v0), (t1, v1) in zip(zip(times, values), list(zip(times, values))[1:]):
            if not (math.isnan(v0) or math.isnan(v1)):
                assert t1 >= t0, (label, t0, t1)
        assert sum(math.isnan(v) for v in values) == 2, label
        assert finite[-1][0] == pytest.approx(3 * 0.019, abs=1e-9), label
    times, values = data['/joint_states/position[0]']
    assert (times[19], values[19]) == pytest.approx((0.019, 1.9))  # the end of episode 1
    assert math.isnan(values[20]) and (times[21], values[21]) == pytest.approx((0.019, 0.0))
    assert series.resets == pytest.approx([0.019, 0.038])
    assert 'episodes end to end' in series.xlabel() and '3 episodes' in series.xlabel()
    assert plot.main(['--bag', path, '/joint_states/position[0]', '-o',
                      str(tmp_path / 'loop.png'), *options]) == 0


def test_plot_names_array_entries_by_their_layout(tmp_path):
    """/controller/state entries are labelled e1_1, ..., not data[4] (issue 25 item 7)."""
    path = looped_bag(tmp_path / 'names', episodes=1)
    series = _series(path, ['/controller/state/data[4]', '/effort_controller/commands/data'])
    assert series.names['/controller/state/data[4]'] == '/controller/state/e1_1'
    # no names in the layout: the index stays
    assert series.names['/effort_controller/commands/data[0]'] == \
        '/effort_controller/commands/data[0]'
    assert series.ylabel(['/controller/state/data[4]']) == 'e1_1 [rad]'
    import matplotlib.pyplot as plt
    figure = plt.figure()
    try:
        axes = plot.draw_figure(figure, series, 'x')[0]
        labels = [line.get_label() for line in axes.get_lines()]
    finally:
        plt.close(figure)
    assert '/controller/state/e1_1' in labels and '/controller/state/data[4]' not in labels
    assert plot.layout_name(Float64MultiArray(data=[1.0]), 'data[0]') is None
