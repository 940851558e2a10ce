"""The pure pieces of the parameter work: cutting, file checks, overrides, param's values."""

import os
import socket

from nnftsmc_ros.param_values import (check_overrides, check_regular_file, cut, MAX_ECHO,
                                      override_value, short_repr)
import pytest

pytestmark = pytest.mark.unit


def test_cut_and_short_repr_bound_the_echo():
    assert cut('x' * 10) == 'x' * 10
    text = cut('x' * 1_000_000)
    assert len(text) == MAX_ECHO and text.endswith('...')
    assert cut('a\nb\t c') == 'a b c'  # one line
    assert len(short_repr('y' * 1000)) == 80
    assert short_repr(10 ** 5000) == '<int>'  # more digits than repr allows


def test_regular_files_pass_and_the_rest_is_refused(tmp_path):
    regular = tmp_path / 'a.npz'
    regular.write_bytes(b'x')
    assert check_regular_file('checkpoint', str(regular)) == str(regular)
    link = tmp_path / 'link.npz'
    os.symlink(regular, link)
    assert check_regular_file('checkpoint', str(link)) == str(link)  # to a regular file
    for path in ('', str(tmp_path / 'missing.npz')):  # the reader says it is missing
        assert check_regular_file('checkpoint', path) == path
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(tmp_path / 'sock'))
    try:
        for path, kind in ((fifo, r'a FIFO \(pipe\)'), ('/dev/null', 'a character device'),
                           (tmp_path, 'a directory'), (tmp_path / 'sock', 'a socket')):
            with pytest.raises(ValueError, match=f'checkpoint: .* is {kind}, not a regular'):
                check_regular_file('checkpoint', str(path))
    finally:
        sock.close()
    dangling = tmp_path / 'to_fifo'
    os.symlink(fifo, dangling)
    with pytest.raises(ValueError, match='FIFO'):
        check_regular_file('scenario_file', str(dangling))


@pytest.mark.parametrize('argv, words', [
    (['x', '--ros-args', '-p', 'a:=[1,'], 'not valid YAML'),
    (['x', '--ros-args', '-p', 'a:="abc'], 'not valid YAML'),
    (['x', '--ros-args', '-p', 'a:=[1, 2.0]'], 'one type'),
    (['x', '--ros-args', '-p', 'a:={b: 1}'], 'a mapping'),
    (['x', '--ros-args', '-p', 'a=1'], 'expected name:=value'),
    (['x', '--ros-args', '--param'], 'needs name:=value'),
    (['x', '--ros-args', '-r', 'a:=b', '-p', ':=1'], 'expected name:=value')])
def test_malformed_overrides_are_named(argv, words):
    problem = check_overrides(argv)
    assert problem is not None and words in problem and '\n' not in problem


def test_good_overrides_and_values_outside_ros_args_pass():
    assert check_overrides(['x', '--ros-args', '-p', 'a:=1', '-p', 'b:=[1.0, 2.0]', '-p',
                            'c:=abc', '-p', 'd:=[]', '--', '-p', 'e:=[1,']) is None
    assert check_overrides(['x', '-p', 'a:=[1,']) is None  # not a ROS argument


def test_override_values_as_rcl_reads_them():
    assert override_value('1e6') == 1e6 and isinstance(override_value('1e6'), float)
    assert override_value('120') == 120 and override_value('true') is True
    assert override_value('"1e6"') == '1e6' and override_value('abc') == 'abc'
    assert override_value('[1e2, 2e2]') == [100.0, 200.0]


@pytest.mark.ros  # the param module imports rclpy
def test_param_values_parse_fit_format_and_dump():
    import yaml
    from nnftsmc_ros.tools.param import (dump_document, fit_type, format_get, node_name,
                                         parse_value)
    from nnftsmc_ros.tools.topics import ToolError
    assert parse_value('120') == 120 and parse_value('120.0') == 120.0
    assert parse_value('true') is True and parse_value('abc') == 'abc'
    assert parse_value('[1, 2.5]') == [1.0, 2.5] and parse_value('[1, abc]') == '[1, abc]'
    assert parse_value('{a: 1}') == '{a: 1}' and parse_value('') == ''
    assert fit_type('kd', 120, 3, False) == 120.0 and fit_type('kd', '1e9', 3, False) == 1e9
    assert fit_type('w', [1, 2], 8, False) == [1.0, 2.0] and fit_type('x', 'abc', 4, True) == 'abc'
    # A dynamically typed number (a gain: one number or one per joint) takes numbers as doubles.
    assert fit_type('kd', 120, 3, True) == 120.0 and fit_type('kd', [1, 2], 3, True) == [1.0, 2.0]
    assert fit_type('torque_limit', 50, 8, True) == 50.0
    for dynamic in (False, True):
        with pytest.raises(ToolError, match="kd is a double; 'abc' is a string"):
            fit_type('kd', 'abc', 3, dynamic)
    with pytest.raises(ToolError, match='flag is a bool; 1 is an integer'):
        fit_type('flag', 1, 1, False)
    assert format_get(160.0, 3) == 'Double value is: 160.0'
    assert format_get([0.0, 1.5], 8) == 'Double values are: [0.0, 1.5]'
    assert format_get(True, 1, hide_type=True) == 'true'
    assert node_name('controller') == '/controller' and node_name('/ns/c') == '/ns/c'
    text = dump_document('/controller', {'nnftsmc.kd': 160.0, 'control_law': 'tsmc',
                                         'cpu_affinity': (0, 1)})
    assert yaml.safe_load(text) == {'/controller': {'ros__parameters': {
        'control_law': 'tsmc', 'cpu_affinity': [0, 1], 'nnftsmc': {'kd': 160.0}}}}


@pytest.mark.ros  # the topic module imports rclpy
def test_rate_window():
    from nnftsmc_ros.tools.topic import format_rate, RateWindow
    window = RateWindow(3)
    assert window.stats() is None
    for t in (0.0, 0.001, 0.002, 0.004):
        window.add(t)
    rate, low, high, std, n = window.stats()  # the last 3: gaps 1 ms and 2 ms
    assert n == 3 and abs(rate - 1 / 0.0015) < 1e-6 and (low, high) == pytest.approx(
        (0.001, 0.002))
    assert format_rate(window.stats()).startswith('average rate: 666.667\n\tmin: 0.001s')
