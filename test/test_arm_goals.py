"""The goal checks of ``tools/arm_goals.py`` (issue 22 section 4) on made-up metrics."""

from nnftsmc_ros.tools.arm_goals import check, scenario_paths
import pytest

pytestmark = pytest.mark.unit


def metrics(es, tv, diverged=None):
    """Return a law's metrics with E_s ``es`` and TV ``tv`` per joint."""
    return {'rms_position': list(es), 'rms_velocity': [0.1] * len(es),
            'torque_tv_per_s': list(tv), 'diverged_at': diverged}


def results(ddpg_es, ddpg_tv=(10.0, 10.0, 10.0), tde=(0.01, 0.01, 0.01), diverged=None):
    """Return the six laws' metrics: the four beaten laws at 0.1 rad, NNFTSMC TV 1000."""
    out = {name: metrics((0.1, 0.1, 0.1), (1000.0,) * 3)
           for name in ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc')}
    out['tde_nnftsmc'] = metrics(tde, (20.0,) * 3)
    out['ddpg_nnftsmc'] = metrics(ddpg_es, ddpg_tv, diverged)
    return out


def verdicts(res, default=True):
    """Return {criterion: passed}."""
    return {name: ok for name, ok, _ in check(res, default)}


def test_all_pass():
    """Below all four, 1/10 of NNFTSMC, within 5 % of TDE, TV 1/100: every check passes."""
    v = verdicts(results((0.005, 0.009, 0.0099), tde=(0.01, 0.01, 0.0095)))
    assert v == {'below_laws': True, 'tenth_nnftsmc': True, 'near_tde': True,
                 'tv_tenth': True, 'finite': True}


def test_each_criterion_can_fail_on_one_joint():
    """One joint out of bounds fails its criterion, the others stay."""
    assert verdicts(results((0.005, 0.2, 0.005)))['below_laws'] is False
    assert verdicts(results((0.005, 0.011, 0.005)))['tenth_nnftsmc'] is False
    assert verdicts(results((0.005, 0.0106, 0.005)))['near_tde'] is False
    assert verdicts(results((0.005,) * 3, ddpg_tv=(10.0, 101.0, 10.0)))['tv_tenth'] is False
    assert verdicts(results((0.005, float('nan'), 0.005)))['finite'] is False
    assert verdicts(results((0.005,) * 3, diverged=1.5))['finite'] is False


def test_tenth_applies_to_the_default_scenario_only():
    """A held-out scenario has no 1/10-of-NNFTSMC check."""
    assert 'tenth_nnftsmc' not in verdicts(results((0.05,) * 3), default=False)


@pytest.mark.parametrize('robot', ['ur5', 'panda'])
def test_scenarios_are_the_default_and_the_held_out_set(robot):
    """The default scenario first, then at least eight held-out ones."""
    paths = scenario_paths(robot)
    assert paths[0].endswith(f'config/scenarios/{robot}_default.yaml')
    assert len(paths) >= 9 and all(f'unseen_{robot}' in p for p in paths[1:])
