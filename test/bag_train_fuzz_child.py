"""
The training-path fuzz, run in its own process by ``test_fuzz_bag_training.py``.

Hypothesis draws the messages of a run's bag (joint counts and names, the arm's or not, in
any order; values with NaN, inf and huge numbers; stamps and log times in any order, gaps,
restarts at tick 0; commands of any length; big- or little-endian CDR; damaged bytes inside
messages; compression and chunk sizes) and runs the training path on each in-process: the
dataset builder (:func:`load_bags`, for the paper arm or Panda) and one update of
:func:`train_offline` when there are rows.  Anything but a clean return or a BagError is a
failure (printed with its traceback, exit 1).  The parent caps this process's address
space and measures its peak memory.  Prints one JSON line: examples, rows seen and the
largest CPU time of one example (s).

Usage: ``python bag_train_fuzz_child.py <work dir> <examples>`` (the same examples every
run; ``BAG_FUZZ_RANDOM=1`` draws new ones).
"""

import json
import os
import resource
import shutil
import sys

from hostile_bag_utils import TS, write_mcap
from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.bags import BagError, resolve_schema
from nnftsmc_ros.bags.dataset import load_bags
from nnftsmc_ros.learning.arm_design import design_for
from nnftsmc_ros.learning.bag_training import OfflineConfig, train_offline
import numpy as np

WORK = sys.argv[1]
EXAMPLES = int(sys.argv[2])
JS = 'sensor_msgs/msg/JointState'
FA = 'std_msgs/msg/Float64MultiArray'
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = {'paper': load_scenario(),
             'panda': load_scenario(os.path.join(REPO, 'config', 'scenarios',
                                                 'panda_default.yaml'))}
NAMES = {'paper': ['joint1', 'joint2'], 'panda': [f'panda_joint{i}' for i in range(1, 8)]}
VALUES = st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.0, float('nan'), float('inf'),
                                                          -1e300, 1e300, 5e-324]))
stats = {'examples': 0, 'rows': 0, 'max_cpu': 0.0}


def joint_state(sec, nanosec, names, position, velocity, effort, big_endian):
    """Return CDR bytes of a JointState (rosbags' encoder), little- or big-endian."""
    t = TS.types
    msg = t[JS](header=t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=''),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64))
    return bytes(TS.serialize_cdr(msg, JS, little_endian=not big_endian))


def float_array(values, big_endian):
    """Return CDR bytes of a Float64MultiArray (no dims)."""
    t = TS.types
    msg = t[FA](layout=t['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
                data=np.array(values, dtype=np.float64))
    return bytes(TS.serialize_cdr(msg, FA, little_endian=not big_endian))


@st.composite
def run_bags(draw):
    """Draw a run's bag; return (folder, arm)."""
    index = stats['examples']
    folder = os.path.join(WORK, f'r{index}')
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    arm = draw(st.sampled_from(['paper', 'paper', 'panda']))
    names = list(NAMES[arm])
    n = len(names)
    ticks = draw(st.integers(0, 80))
    restart = draw(st.integers(0, ticks))
    big = draw(st.booleans())
    msgs, log = [], 10**18
    for i in range(ticks):
        k = i if i < restart else i - restart
        k = draw(st.sampled_from([k, k, k, k, -k, 2**31 - 1, k + 1000]))
        sec, nsec = divmod(k * 1_000_000, 10**9)
        sec = max(-2**31, min(2**31 - 1, sec))
        count, these = n, names
        if (i or not draw(st.integers(0, 4))) and not draw(st.integers(0, 7)):
            # another joint count or other names (the first state's: a refusal)
            count = draw(st.sampled_from([n - 1, n + 1, 0, n]))
            these = draw(st.sampled_from([names[::-1], ['x'] * count, names[:count]]))
            these = (list(these) + ['y'] * count)[:count]
        row = [draw(VALUES) if draw(st.integers(0, 9)) == 0 else 0.1 * j
               for j in range(3 * count)]
        state = joint_state(sec, nsec, these, row[:count], row[count:2 * count],
                            row[2 * count:] if draw(st.booleans()) else [], big)
        ref = joint_state(sec, nsec, names, [0.1] * n, [0.0] * n, [], big)
        cmd = float_array([draw(VALUES) if draw(st.integers(0, 9)) == 0 else 1.0
                           for _ in range(draw(st.sampled_from([n, n, n, n + 1, 0])))], big)
        for topic, data in ((0, state), (1, cmd), (2, ref)):
            log += draw(st.sampled_from([1000, 1000, 1000, 0, -500]))
            if draw(st.integers(0, 19)):
                msgs.append((topic, max(0, log), data))
    damage = draw(st.lists(st.tuples(st.integers(0, max(0, len(msgs) - 1)),
                                     st.integers(0, 300), st.integers(1, 255)), max_size=5))
    for which, at, xor in damage:
        if msgs:
            topic, stamp, data = msgs[which]
            data = bytearray(data)
            if at < len(data):
                data[at] ^= xor
            else:
                data = data[:at % max(1, len(data))]
            msgs[which] = (topic, stamp, bytes(data))
    topics = [('/joint_states', JS, resolve_schema(JS)),
              ('/effort_controller/commands', FA, resolve_schema(FA)),
              ('/reference', JS, resolve_schema(JS))]
    write_mcap(os.path.join(folder, 'run_0.mcap'), topics, msgs,
               compression=draw(st.sampled_from(['zstd', 'lz4', 'none'])),
               chunk_size=draw(st.sampled_from([64, 4096, 1 << 20])))
    return folder, arm


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          derandomize=not os.environ.get('BAG_FUZZ_RANDOM'),
          suppress_health_check=list(HealthCheck))
@given(run_bags())
def fuzz(drawn):
    """Run the dataset builder and one offline update: each returns or raises BagError."""
    folder, arm = drawn
    stats['examples'] += 1
    before = resource.getrusage(resource.RUSAGE_SELF)
    scenario = SCENARIOS[arm]
    design = design_for(scenario.robot.name if scenario.robot else None, scenario.n)
    try:
        rows, reports = load_bags([folder], scenario, design)
    except BagError:
        rows = None
    if rows is not None:
        assert rows.shape[1] == 12 * scenario.n
        assert np.all(np.isfinite(rows))
        assert len(reports[0].summary()) < 5000
        stats['rows'] += rows.shape[0]
        if rows.shape[0] >= 2:
            train_offline(rows, OfflineConfig(warm_updates=1, ddpg_updates=1,
                                              critic_warmup=0, batch_size=8, log_every=1,
                                              design=design))
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stats['max_cpu'] = max(stats['max_cpu'], cpu)
    assert cpu < 30.0, cpu
    shutil.rmtree(folder, ignore_errors=True)


if __name__ == '__main__':
    fuzz()
    print(json.dumps(stats))
