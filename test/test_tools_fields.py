"""Unit tests of nnftsmc_ros.tools.fields: path parsing, extraction, YAML, topic splitting."""

import array

from nnftsmc_ros.tools.fields import (
    extract, field_names, FieldError, format_path, numeric_values, parse_path,
    split_topic_field, stamp_seconds, to_plain, to_yaml)
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
import yaml

pytestmark = pytest.mark.unit


def joint_state():
    msg = JointState(name=['joint1', 'joint2'], position=[0.5, -1.25], velocity=[1.0, 2.0])
    msg.header.stamp.sec = 3
    msg.header.stamp.nanosec = 250_000_000
    msg.header.frame_id = 'base'
    return msg


@pytest.mark.parametrize('text, tokens', [
    ('', []),
    ('position', ['position']),
    ('position[0]', ['position', 0]),
    ('header.stamp.sec', ['header', 'stamp', 'sec']),
    ('/header/stamp/sec', ['header', 'stamp', 'sec']),
    ('.data[-1]', ['data', -1]),
    ('layout.dim[0].size', ['layout', 'dim', 0, 'size']),
    ('a[1][2]', ['a', 1, 2]),
    ('a[ 3 ]', ['a', 3]),
])
def test_parse_path(text, tokens):
    assert parse_path(text) == tokens
    assert parse_path(format_path(tokens)) == tokens


@pytest.mark.parametrize('text', ['a..b', 'a.', 'a[', 'a[x]', '[0]', 'a b', 'a[0]b', '3a'])
def test_parse_path_errors(text):
    with pytest.raises(FieldError):
        parse_path(text)


def test_field_names_of_messages_and_objects():
    assert field_names(joint_state()) == ['header', 'name', 'position', 'velocity', 'effort']
    assert field_names(joint_state().header) == ['stamp', 'frame_id']

    class Slotted:
        __slots__ = ('_x', 'y')

    class Plain:
        def __init__(self):
            self.a = 1
            self._hidden = 2

    assert field_names(Slotted()) == ['x', 'y']
    assert field_names(Plain()) == ['a']
    assert field_names({'k': 1}) == ['k']
    assert field_names(1.5) == [] and field_names([1, 2]) == []


def test_extract_nested_fields_and_indices():
    msg = joint_state()
    assert extract(msg, 'position[0]') == 0.5
    assert extract(msg, 'position[-1]') == -1.25
    assert extract(msg, 'header.stamp.sec') == 3
    assert extract(msg, 'header.frame_id') == 'base'
    assert extract(msg, 'name[1]') == 'joint2'
    assert extract(msg, '') is msg
    multi = Float64MultiArray(data=[1.0, 2.0, 3.0])
    multi.layout.dim.append(MultiArrayDimension(label='x', size=3, stride=3))
    assert extract(multi, 'layout.dim[0].size') == 3
    assert extract(multi, 'data[2]') == 3.0


def test_extract_errors_name_the_available_fields():
    msg = joint_state()
    with pytest.raises(FieldError) as err:
        extract(msg, 'header.stmp')
    assert "no field 'stmp'" in str(err.value)
    assert 'stamp, frame_id' in str(err.value)
    with pytest.raises(FieldError) as err:
        extract(msg, 'positions')
    assert 'header, name, position, velocity, effort' in str(err.value)
    with pytest.raises(FieldError) as err:
        extract(msg, 'position[2]')
    assert 'has 2 element(s)' in str(err.value)
    with pytest.raises(FieldError) as err:
        extract(msg, 'header[0]')
    assert 'not an array' in str(err.value) and 'stamp' in str(err.value)
    with pytest.raises(FieldError):
        extract(msg, 'position.x')


def test_to_plain_converts_arrays_and_numpy():
    values = {'a': array.array('d', [1.0, 2.0]), 'b': np.array([1, 2], dtype=np.int32),
              'c': np.float64(0.5)}
    assert to_plain(values) == {'a': [1.0, 2.0], 'b': [1, 2], 'c': 0.5}
    assert to_plain([1, 2, 3], max_length=2) == [1, 2, '...']
    assert to_plain([1, 2, 3], no_arrays=True) == '<array type: 3 elements>'


def test_to_yaml_matches_ros2_topic_echo_layout():
    text = to_yaml(joint_state())
    # The layout rosidl_runtime_py.message_to_yaml (PyYAML block style) gives.
    assert text == '\n'.join([
        'header:', '  stamp:', '    sec: 3', '    nanosec: 250000000', '  frame_id: base',
        'name:', '- joint1', '- joint2', 'position:', '- 0.5', '- -1.25', 'velocity:',
        '- 1.0', '- 2.0', 'effort: []'])
    assert yaml.safe_load(text)['position'] == [0.5, -1.25]
    multi = Float64MultiArray(data=[1.0, float('nan'), float('inf')])
    multi.layout.dim.append(MultiArrayDimension(label='x', size=3, stride=3))
    loaded = yaml.safe_load(to_yaml(multi))
    assert loaded['layout']['dim'] == [{'label': 'x', 'size': 3, 'stride': 3}]
    assert np.isnan(loaded['data'][1]) and loaded['data'][2] == float('inf')
    assert to_yaml(3) == '3'
    assert yaml.safe_load(to_yaml(multi, flow=True))['data'][0] == 1.0


@pytest.mark.parametrize('text', [
    '', 'true', 'no', '0.5', '12', 'a: b', "it's", '- x', 'line\nbreak', ' lead', '#x',
    'plain text', '/joint_states', 'null', '~', '[1]', '{a}', 'tab\there'])
def test_to_yaml_strings_round_trip(text):
    assert yaml.safe_load(to_yaml(String(data=text)))['data'] == text


def test_split_topic_field_prefers_the_longest_topic():
    topics = ['/controller', '/controller/state', '/joint_states']
    assert split_topic_field('/controller/state/data[0]', topics) == (
        '/controller/state', 'data[0]')
    assert split_topic_field('/joint_states/position[1]', topics) == (
        '/joint_states', 'position[1]')
    assert split_topic_field('joint_states.header.stamp', topics) == (
        '/joint_states', 'header.stamp')
    assert split_topic_field('/joint_states', topics) == ('/joint_states', '')
    with pytest.raises(FieldError) as err:
        split_topic_field('/joint_statesx/position', topics)
    assert '/joint_states' in str(err.value)


def test_numeric_values_and_stamp():
    msg = joint_state()
    assert numeric_values(extract(msg, 'position'), 'p') == [('p[0]', 0.5), ('p[1]', -1.25)]
    assert numeric_values(True, 'b') == [('b', 1.0)]
    assert numeric_values(np.float32(2.0), 'f') == [('f', 2.0)]
    with pytest.raises(FieldError) as err:
        numeric_values(msg.header, 'h')
    assert 'stamp' in str(err.value)
    with pytest.raises(FieldError):
        numeric_values(msg.name, 'n')
    with pytest.raises(FieldError):
        numeric_values('text', 's')
    assert stamp_seconds(msg) == pytest.approx(3.25)
    assert stamp_seconds(Float64MultiArray()) is None
