"""The bang-bang oracle of control/reach_bound.py: how fast 1 rad can go under the limit."""

import dataclasses
import math

from nnftsmc_ros.arm.dynamics import ArmParameters
from nnftsmc_ros.arm.scenario import load_scenario, scenario_from_dict
from nnftsmc_ros.control.reach_bound import double_integrator_time, min_reach_time
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.tools.rl_eval import settling_time
import numpy as np
import pytest

pytestmark = pytest.mark.unit

FAR = 'test/data/unseen/unseen_far_joint1_rest.yaml'


def _brute_force_double_integrator(e0, v0, a, band):
    """
    Return the stop time (s) of bang-bang x'' = -a then +a, by brute force.

    Over a fine grid of switch times, the latest switch that still stops (x' = 0) at
    x >= band.
    """
    switch = np.linspace(0.0, 3.0, 300001)
    x = e0 + v0 * switch - 0.5 * a * switch ** 2     # accelerate toward 0
    v = v0 - a * switch
    x_stop = x - v * v / (2.0 * a)                   # then brake at +a until v = 0
    ok = np.flatnonzero(x_stop >= band)
    k = ok[-1]
    return switch[k] + (-v[k]) / a


@pytest.mark.parametrize('v0', [0.0, -1.0])
def test_double_integrator_formula(v0):
    """2 sqrt(e0 / a) from rest; with an initial speed toward the target, less."""
    assert double_integrator_time(1.0, 4.0) == pytest.approx(1.0)
    t = double_integrator_time(1.0, 30.0, band=0.01, v0=v0)
    brute = _brute_force_double_integrator(1.0, v0, 30.0, 0.01)
    assert t == pytest.approx(brute, abs=1e-4)


def test_oracle_on_a_pure_double_integrator():
    """No gravity, friction or disturbance, joint 2 held at 0: joint 1 is x'' = u, |u| <= L/M11."""
    sc = scenario_from_dict({
        'name': 'double_integrator', 'duration': 3.0, 'dt': 0.001,
        'initial_state': {'position': [1.0, 0.0], 'velocity': [0.0, 0.0]},
        'reference': [{'offset': 0.0}, {'offset': 0.0}],
        'plant': {'friction': 0.0, 'disturbance_amplitude': 0.0, 'torque_limit': [100.0, 1e5]}})
    sc = dataclasses.replace(sc, params=ArmParameters(e2=0.0, friction=0.0,
                                                      disturbance_amplitude=0.0))
    rho1, _, rho3, _ = sc.params.rho()
    a = 100.0 / (rho1 + 2.0 * rho3)  # rad/s^2 at q2 = 0
    t, _ = min_reach_time(sc, 0)
    assert t == pytest.approx(double_integrator_time(1.0, a, band=0.01), abs=3e-3)
    assert t == pytest.approx(2.0 * math.sqrt(0.99 / a), abs=3e-3)


def test_far_start_is_reachable_in_half_a_second_and_no_law_beats_the_oracle():
    """
    From 1 rad off at rest (unseen_far_joint1_rest), 400 / 200 N m: about 0.33 s.

    So goal (b) of issue 9 (0.5 s) is physically possible; a real law (the expert with the
    far-error slope raised to 10 1/s, doc/ddpg.md) settles later than the oracle's stop.
    """
    sc = dataclasses.replace(load_scenario(FAR), torque_limit=(400.0, 200.0))
    t, switch = min_reach_time(sc, 0)
    assert 0.25 < t < 0.4 and 0.0 < switch < t
    t_loose, _ = min_reach_time(sc, 0, limit=(800.0, 400.0))
    assert t_loose < t  # more torque, faster
    ep = run_episode(sc, build_law(sc, 'tde_nnftsmc', {'lambda_large': 10.0}), steps=2000)
    settle = settling_time(ep.t, ep.q[:, 0] - ep.qd[:, 0])
    assert settle is not None and settle > t
