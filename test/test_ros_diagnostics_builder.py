"""The /diagnostics message builder (diagnostic_msgs only, no rclpy) and arm_sim's status."""

from dataclasses import replace
import math
import sys

from diagnostic_msgs.msg import DiagnosticStatus
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore
from nnftsmc_ros.ros.diagnostics import (format_value, key_values, make_array, make_status,
                                         status_dict)
import pytest

pytestmark = pytest.mark.unit


def test_values_become_key_value_strings():
    """Numbers in full, bools lower case, lists bracketed, long values cut."""
    assert key_values({'ticks': 12, 'x': 0.1, 'ok': True, 'lim': [400.0, 200.0], 'n': None}) == [
        ('ticks', '12'), ('x', '0.1'), ('ok', 'true'), ('lim', '[400.0, 200.0]'), ('n', '')]
    assert format_value(math.nan) == 'nan' and len(format_value('a' * 1000)) == 200


def test_status_and_array():
    """Name, level (name or byte), message, values; the array holds the statuses."""
    status = make_status('arm_sim', 'ERROR', 'fault: x', {'fault': True}, hardware_id='s')
    assert status.level == DiagnosticStatus.ERROR and status.hardware_id == 's'
    assert status_dict(status) == ('ERROR', 'fault: x', {'fault': 'true'})
    assert make_status('n', DiagnosticStatus.WARN, '').level == DiagnosticStatus.WARN
    array = make_array([status, make_status('other', 'OK', 'fine')])
    assert [s.name for s in array.status] == ['arm_sim', 'other']


def test_arm_sim_status_levels():
    """OK at rest; WARN after rejected or clamped commands (once); ERROR on a fault."""
    core = ArmSimCore(replace(load_scenario(), duration=0.1, torque_limit=None), 'lockstep')
    assert core.status()[0] == 'OK'
    core.start(0.0)
    core.published(0.0)
    core.command([math.nan, 0.0], 0.001)
    level, message, values = core.status()
    assert level == 'WARN' and '1 commands rejected' in message
    assert values['commands rejected'] == 1 and values['mode'] == 'lockstep'
    assert core.status()[0] == 'OK'  # nothing new since the last status
    core.command([1e30, 0.0], 0.002)
    level, message, values = core.status()
    assert level == 'ERROR' and values['fault'] is True and values['faults'] == 1
    assert 'tau' in values['fault reason']
    pairs = dict(key_values(values))
    for key in ('tick', 'commands received', 'commands rejected', 'commands clamped',
                'watchdog trips', 'fault', 'mode'):
        assert key in pairs


@pytest.mark.processes
def test_core_modules_import_no_rclpy():
    """arm_sim's core (and the diagnostics builder) load without rclpy (a fresh interpreter)."""
    import subprocess
    code = ('import sys\n'
            'import nnftsmc_ros.arm.sim_loop, nnftsmc_ros.arm.sim_params\n'
            'import nnftsmc_ros.arm.start_gate, nnftsmc_ros.arm.limits\n'
            'import nnftsmc_ros.ros.diagnostics\n'
            'assert "rclpy" not in sys.modules, "rclpy imported"\n'
            'print("OK")\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and 'OK' in out.stdout, out.stdout + out.stderr
