"""arm_goals' second TV figure: the arm's total TV over NNFTSMC's, beside the per-joint check."""

from nnftsmc_ros.tools.arm_goals import check, LAW_NAMES, render, total_tv_ratio
import pytest
from test_arm_goals_render import write_parts

pytestmark = pytest.mark.unit


def _results(ddpg_tv):
    """Return {law: metrics} of 2 joints, NNFTSMC's TV (100, 1) N m/s, DDPG's as given."""
    out = {}
    for name in LAW_NAMES:
        tv = ddpg_tv if name == 'ddpg_nnftsmc' else [100.0, 1.0]
        out[name] = {'rms_position': [0.01, 0.001], 'rms_velocity': [0.1, 0.1],
                     'torque_tv_per_s': tv, 'diverged_at': None}
    return out


def test_total_tv_ratio_sums_the_joints_and_is_not_one_of_the_checks(tmp_path):
    """A quiet wrist with NNFTSMC at 1 N m/s fails the per-joint check, not the total."""
    quiet = _results([5.0, 0.5])  # joint 2: 0.5 x NNFTSMC's; total 5.5 / 101
    assert total_tv_ratio(quiet) == pytest.approx(5.5 / 101.0, rel=1e-15)
    checks = {c[0]: c[1] for c in check(quiet, False)}
    assert checks['tv_tenth'] is False and 'tv_total' not in checks
    loud = _results([20.0, 0.05])  # total 20.05 / 101 > 1/10
    assert total_tv_ratio(loud) > 0.1
    paths = write_parts(tmp_path, [('x_default', quiet), ('unseen_x_b', loud)])
    last = render(paths).splitlines()[-1]
    assert 'total TV <= 1/10 of NNFTSMC in 1/2' in last
