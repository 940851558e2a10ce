"""
The demo's online step from the shipped checkpoint, short: the closed-loop guard over ROS.

Three 2 s episodes, one law compared, no bags; the guard on 4 drawn scenarios of 1 s.
"""

import json

from nnftsmc_ros.learning.closed_loop_guard import ClosedLoopConfig, ClosedLoopGuard
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.tools.demo import CHECKED, main as demo_main
import pytest

pytestmark = pytest.mark.processes


def test_online_step_from_the_shipped_checkpoint_never_publishes_worse(tmp_path):
    """Every published pair passed the guard; no episode got more than 10 % worse."""
    out = tmp_path / 'run'
    assert demo_main(['--episodes', '3', '--duration', '2', '--controllers', 'ddpg_nnftsmc',
                      '--no-bags', '--warm-updates', '200', '--guard-draws', '4',
                      '--guard-window', '1', '--output', str(out)]) == 0
    results = json.loads((out / 'results.json').read_text())
    online = results['online']
    assert online['start'] == default_checkpoint_path()
    curve = results['online_learning']
    assert len(curve) == 3
    shipped, _ = load_checkpoint(default_checkpoint_path())
    assert curve[0]['weights_version_start'] == shipped.version  # the trainer's first latch
    # The guard's own record: each publication scored not worse than what it replaced.
    learned, meta = load_checkpoint(str(out / 'online_compensator.npz'))
    assert meta['guard'] == 'closed_loop'
    checks = [e['closed_loop'] for e in meta['guard_log'] if 'closed_loop' in e]
    assert checks, 'no closed-loop check ran'
    for c in checks:
        if c['choice']:
            assert c['cost'] <= c['cost_published']
            assert all(a <= b * 1.2 for a, b in zip(c['scenario_costs'],
                                                    c['scenario_costs_published']))
    # Independently: the final published pair is not worse than the shipped one, on the
    # guard's own scenarios (the 4 draws and the scenario's nominal-model twin): the guard
    # judges every publication against the start pair too, so its slack does not add up.
    twin = out / 'guard_twin.yaml'
    assert str(twin) in meta['guard_closed_loop']['scenarios']
    guard = ClosedLoopGuard(ClosedLoopConfig(draws=4, window_s=1.0, scenarios=(str(twin),)))
    assert guard.passes(guard.evaluate(learned), guard.evaluate(shipped))
    for c in checks:
        if c['choice']:
            assert c['cost_start'] is not None and c['cost'] <= c['cost_start']
    # The episodes: none more than 10 % worse than the one before, on E_s, E_v, TV.
    for before, after in zip(curve, curve[1:]):
        for key, name in CHECKED:
            for j in range(2):
                assert after[key][j] <= 1.10 * before[key][j], (name, j, before, after)
    assert online['checks']['no_worse'] is True
    report = (out / 'report.md').read_text()
    for name in ('rl_curves_joint1.png', 'rl_curves_joint2.png', 'rl_curves_pure.png'):
        assert (out / name).stat().st_size > 1000 and f']({name})' in report
    assert 'Learning curves of the RL stage (5 seeds; made offline' in report
    assert 'no episode more than 10 % worse than the one before: yes' in report
    assert '| 3 |' in report and 'published version' in report
