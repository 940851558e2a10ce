"""
The URDF arms' default gains of tsmc, ntsmc and rbf_smc track without chattering (issue 22).

Each law with its defaults (``controllers.ROBOT_GAINS``, picked per joint by
``gain_sweep --ladder``, doc/n_joints.md) on each arm's default scenario, 3 s headless (as
picked): the worst joint's E_s is below the bound and no joint's torque TV reaches twice
the chatter level the pick excluded (gain_sweep.CHATTER_FRACTION x 2 tau_max / dt).
Before the per-joint defaults NTSMC's worst joint on Panda was 0.19 rad over 10 s.
"""

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.gain_sweep import CHATTER_FRACTION, pick_per_joint, tracking
from nnftsmc_ros.control.simulate import build_law
import pytest

pytestmark = pytest.mark.unit

STEPS = 3000

#: (arm, law): rad, the bound of the worst joint's E_s over STEPS ticks.
#: Measured with the defaults 0.025, 0.036, 0.025, 0.010, 0.019, 0.010; with the previous
#: defaults (one number for all joints) 0.071, 0.29, 0.042, 0.027, 0.052, 0.044.
BOUNDS = {('panda', 'tsmc'): 0.035, ('panda', 'ntsmc'): 0.05, ('panda', 'rbf_smc'): 0.035,
          ('ur5', 'tsmc'): 0.015, ('ur5', 'ntsmc'): 0.025, ('ur5', 'rbf_smc'): 0.015}
#: x the pick's chatter level: a chattering joint's TV is 2.5 to 20 times it (the ladder on
#: the default scenarios), a tracking joint's at most 1.01 (Panda's joint 2; rbf_smc's joint
#: 7 with the previous kv = 10: 2.07).
CHATTER_MARGIN = 2.0


def scenario(arm):
    return load_scenario(f'config/scenarios/{arm}_default.yaml')


@pytest.mark.parametrize('arm, law', sorted(BOUNDS))
def test_default_gains_track_every_joint_without_chatter(arm, law):
    scn = scenario(arm)
    limit = build_law(scn, law).torque_limit
    out = tracking(scn, law, steps=STEPS)
    assert out['diverged_at'] is None
    assert out['max_E_s'] < BOUNDS[arm, law], out['E_s']
    for j, tv in enumerate(out['TV']):
        assert tv < CHATTER_MARGIN * CHATTER_FRACTION * 2.0 * limit[j] / scn.dt, (
            j + 1, out['TV'])


def test_the_pick_excludes_a_chattering_value_and_takes_the_best_of_the_rest():
    scn = scenario('panda')
    runs, picks = pick_per_joint(scn, 'tsmc', 'kd', {'beta': 3.0}, steps=1000,
                                 ladder=(5.0, 40.0))
    limit = build_law(scn, 'tsmc').torque_limit
    for j, pick in enumerate(picks):
        scale = CHATTER_FRACTION * 2.0 * limit[j] / scn.dt
        ok = [v for v, r in runs.items() if r['TV'][j] < scale]
        assert pick in ok
        assert all(round(runs[pick]['E_s'][j], 4) <= round(runs[v]['E_s'][j], 4) for v in ok)
    assert set(picks) == {5.0, 40.0}  # Panda's wrist chatters at 40, its shoulder not
