"""
The output stage at the effort limits (control.saturation; issue 22, accuracy, sixth pass).

'scale' keeps the nominal acceleration's direction, 'allocate' is the box-constrained optimum
of the acceleration error in the kinetic-energy metric (KKT checked on random cases); both
keep every joint within its limit and leave a torque within the limits bit for bit as it is.
The paper's arm keeps the clamp; Panda's DDPG-NNFTSMC sends the allocated torque and records
it as tau_prev (doc/n_joints_training.md, "A start-up within every joint's limit").
"""

from pathlib import Path

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.control.controllers import default_saturation, make_law
from nnftsmc_ros.control.saturation import (allocate_within_limits, limit_torque,
                                            SATURATION_MODES, scale_into_limits)
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


def _case(rng, n):
    """Return (M SPD, bias, tau beyond some limit, lower, upper) of a random n-joint arm."""
    a = rng.normal(size=(n, n))
    mass = a @ a.T + 0.05 * np.eye(n)
    upper = rng.uniform(5.0, 90.0, n)
    lower = -upper
    bias = rng.uniform(-0.8, 0.8, n) * upper
    tau = bias + rng.normal(0.0, 2.0, n) * upper
    return mass, bias, tau, lower, upper


@pytest.mark.parametrize('n', [2, 6, 7])
def test_allocate_is_the_box_constrained_optimum_kkt(n):
    """Feasible; gradient 0 on free joints, <= 0 at an upper bound, >= 0 at a lower one."""
    rng = np.random.default_rng(n)
    for _ in range(200):
        mass, _, tau, lower, upper = _case(rng, n)
        w = np.linalg.inv(mass)
        x = allocate_within_limits(tau, w, lower, upper)
        assert np.all(x >= lower) and np.all(x <= upper)
        g = w @ (x - tau)
        tol = 1e-9 * np.max(np.abs(w)) * np.max(np.abs(tau))
        at_up, at_low = x >= upper, x <= lower
        free = ~(at_up | at_low)
        assert np.all(np.abs(g[free]) <= tol)
        assert np.all(g[at_up] <= tol) and np.all(g[at_low] >= -tol)
        # No random feasible point does better.
        f = (x - tau) @ w @ (x - tau)
        other = rng.uniform(lower, upper, (50, n))
        assert np.all(np.einsum('ki,ij,kj->k', other - tau, w, other - tau) >= f - tol)


@pytest.mark.parametrize('n', [2, 6, 7])
def test_scale_keeps_the_direction_of_the_nominal_acceleration(n):
    """M^-1 (tau - h) is a factor s in [0, 1] of the law's, and some joint sits at its limit."""
    rng = np.random.default_rng(10 + n)
    for _ in range(200):
        mass, bias, tau, lower, upper = _case(rng, n)
        x = scale_into_limits(tau, bias, lower, upper)
        assert np.all(x >= lower) and np.all(x <= upper)
        asked, got = np.linalg.solve(mass, tau - bias), np.linalg.solve(mass, x - bias)
        s = got @ asked / (asked @ asked)
        assert 0.0 <= s <= 1.0
        assert np.allclose(got, s * asked, rtol=1e-9, atol=1e-9 * np.max(np.abs(asked)))
        if s < 1.0:
            assert np.any(np.isclose(x, upper) | np.isclose(x, lower))


def test_scale_clamps_when_the_bias_alone_is_beyond_a_limit():
    """No s keeps the direction if h is outside the box: the clamp, as the plant applies."""
    lower, upper = -np.ones(3) * 10.0, np.ones(3) * 10.0
    tau, bias = np.array([30.0, 5.0, -20.0]), np.array([12.0, 0.0, 0.0])
    assert np.array_equal(scale_into_limits(tau, bias, lower, upper), [10.0, 5.0, -10.0])


def test_every_stage_leaves_a_torque_within_the_limits_as_it_is():
    """Bit for bit: the same floats when no joint is beyond its limit."""
    rng = np.random.default_rng(3)
    mass, bias, _, lower, upper = _case(rng, 7)
    tau = rng.uniform(0.9, 0.999, 7) * upper * np.sign(rng.normal(size=7))
    tau[2] = upper[2]  # exactly at a limit is within
    for mode in SATURATION_MODES:
        out = limit_torque(mode, tau, mass, bias, lower, upper)
        assert out.tobytes() == tau.tobytes()


def test_bad_values_are_refused_in_one_line_and_the_paper_arm_keeps_the_clamp():
    """Unknown names, a stage on the closed form or on a law without one: one-line errors."""
    paper = load_scenario(str(ROOT / 'config' / 'scenarios' / 'paper_default.yaml'))
    law = build_law(paper, 'ddpg_nnftsmc')
    assert law.saturation == 'clamp' == default_saturation('ddpg_nnftsmc')
    with pytest.raises(ValueError, match='needs a URDF arm') as err:
        law.saturation = 'allocate'
    assert '\n' not in str(err.value)
    model = UrdfModel.load('panda')
    for bad in ('clip', None, 1, ''):
        with pytest.raises(ValueError, match='saturation must be one of') as err:
            make_law('ddpg_nnftsmc', model, 0.001, saturation=bad if bad is not None else 2.0)
        assert '\n' not in str(err.value)
    with pytest.raises(ValueError, match='only ddpg_nnftsmc and tde_nnftsmc'):
        make_law('tsmc', model, 0.001, saturation='scale')
    assert make_law('tsmc', model, 0.001, saturation='clamp').name == 'tsmc'


def test_the_defaults_per_arm():
    """Panda's DDPG-NNFTSMC allocates; UR5, the other laws and the paper arm clamp."""
    assert default_saturation('ddpg_nnftsmc', 'panda') == 'allocate'
    assert default_saturation('ddpg_nnftsmc', 'ur5') == 'clamp'
    assert default_saturation('tde_nnftsmc', 'panda') == 'clamp'
    assert default_saturation('ddpg_nnftsmc', 'paper_arm') == 'clamp'


def test_panda_sends_torques_within_its_limits_and_records_them_as_tau_prev():
    """The start-up of panda_default saturates: every sent torque within, tau_prev = sent."""
    sc = load_scenario(str(ROOT / 'config' / 'scenarios' / 'panda_default.yaml'))
    path = default_checkpoint_path('panda')
    law = build_law(sc, 'ddpg_nnftsmc', compensator=load_compensator(path, robot='panda'))
    assert law.saturation == 'allocate'
    clamp = build_law(sc, 'ddpg_nnftsmc', compensator=load_compensator(path, robot='panda'))
    clamp.saturation = 'clamp'
    limit = np.array(law.torque_limit)
    q, dq = np.array(sc.position), np.array(sc.velocity)
    # A state far off the reference: the law asks more than the limits on some joints.
    qd, dqd, ddqd = q - 0.3, dq - 3.0, np.zeros(7)
    asked = np.array(clamp.compute(0.0, q, dq, qd, dqd, ddqd))
    assert np.any(np.abs(asked) > limit)
    sent = np.array(law.compute(0.0, q, dq, qd, dqd, ddqd))
    assert np.all(np.abs(sent) <= limit) and tuple(sent) == law.tau_prev
    # A state on the reference: nothing saturates, both stages send the same floats.
    law.reset()
    clamp.reset()
    a = law.compute(0.0, q, dq, q, dq, ddqd)
    b = clamp.compute(0.0, q, dq, q, dq, ddqd)
    assert a == b and law.tau_prev == clamp.tau_prev
    ep = run_episode(sc, law, steps=150)
    assert np.all(np.abs(ep.tau) <= limit)


@pytest.mark.processes
def test_lockstep_equals_headless_on_panda_with_the_stage(tmp_path):
    """The shipped Panda checkpoint, 0.3 s of the start-up: the stage acts, ROS == headless."""
    from nnftsmc_ros.harness.ros_runner import run_ros_episode
    from scenario_files import short_scenario
    path = short_scenario(tmp_path, 'panda_default', 0.3)
    ckpt = default_checkpoint_path('panda')
    ros_ep = run_ros_episode(path, 'ddpg_nnftsmc', extra_controller_params={'checkpoint': ckpt},
                             timeout=120.0, workdir=str(tmp_path / 'run'))
    sc = load_scenario(path)
    ref = run_episode(sc, build_law(sc, 'ddpg_nnftsmc',
                                    compensator=load_compensator(ckpt, robot='panda')))
    clamp = build_law(sc, 'ddpg_nnftsmc', compensator=load_compensator(ckpt, robot='panda'))
    clamp.saturation = 'clamp'
    assert not np.array_equal(run_episode(sc, clamp).tau, ref.tau)  # the stage acted
    for field in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        assert np.array_equal(getattr(ros_ep, field), getattr(ref, field)), field
