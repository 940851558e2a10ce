"""Reference, scenario and metric tests."""

import math

from nnftsmc_ros.arm.scenario import (
    default_scenario_path, load_scenario, scenario_from_dict, ScenarioError)
from nnftsmc_ros.arm.trajectory import JointReference, Sine
from nnftsmc_ros.control import metrics
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit


def test_reference_derivatives_against_finite_differences():
    ref = JointReference(0.3, (Sine(1.0, 1.0, 0.0), Sine(0.4, 2.5, 0.7), Sine(0.1, 7.0, -1.0)))
    h = 1e-5
    for t in np.linspace(0.0, 10.0, 37):
        q, dq, ddq = ref.sample(t)
        qp, dqp, _ = ref.sample(t + h)
        qm, dqm, _ = ref.sample(t - h)
        assert dq == pytest.approx((qp - qm) / (2 * h), abs=1e-7)
        assert ddq == pytest.approx((dqp - dqm) / (2 * h), abs=1e-6)
    qa, dqa, ddqa = ref.sample_array(np.array([0.5, 2.0]))
    assert qa[1] == pytest.approx(ref.sample(2.0)[0])


def test_default_scenario_file():
    sc = load_scenario(default_scenario_path())
    assert sc.name == 'paper_default' and sc.steps == 10000 and sc.dt == 0.001
    (qd1, qd2), (dqd1, _), _ = sc.reference.sample(math.pi / 2)
    assert qd1 == pytest.approx(1.0) and qd2 == pytest.approx(1.0) and dqd1 == pytest.approx(0)
    assert sc.params.friction == 2.0 and sc.params.disturbance_amplitude == 10.0


def _base():
    with open(default_scenario_path()) as f:
        return yaml.safe_load(f)


@pytest.mark.parametrize('mutate,field', [
    (lambda d: d.pop('dt'), 'dt'),
    (lambda d: d.update(duration=-1.0), 'duration'),
    (lambda d: d.update(duration='ten'), 'duration'),
    (lambda d: d['initial_state'].update(position=[0.0]), 'initial_state.position'),
    (lambda d: d['initial_state'].update(velocity=[0.0, float('nan')]), 'initial_state.velocity'),
    (lambda d: d.update(reference=d['reference'][:1]), 'reference'),
    (lambda d: d['reference'][1]['sines'][0].pop('amplitude'), 'reference[1].sines[0].amplitude'),
    (lambda d: d['reference'][0]['sines'][0].update(freq=1.0), 'reference[0].sines[0]'),
    (lambda d: d['plant'].update(payload_scale=0.0), 'plant.payload_scale'),
    (lambda d: d['plant'].update(friction=-1.0), 'plant.friction'),
    (lambda d: d['plant'].update(mass=3.0), 'plant'),
    (lambda d: d.update(model_error=-1.0), 'model_error'),
    (lambda d: d.update(name=''), 'name'),
])
def test_malformed_scenarios_rejected_naming_the_field(mutate, field):
    data = _base()
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    assert str(info.value).startswith(field)


def test_malformed_files(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(bad))
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(str(tmp_path / 'missing.yaml'))
    bad.write_text('- just a list\n')
    with pytest.raises(ScenarioError, match='expected a mapping'):
        load_scenario(str(bad))


def test_metrics_by_hand():
    e = np.array([[1.0, 0.0], [-1.0, 2.0], [1.0, 0.0], [1.0, 0.0]])
    assert metrics.rms(e) == pytest.approx([1.0, 1.0])
    tau = np.array([[0.0, 1.0], [2.0, 1.0], [-1.0, 1.0], [-1.0, 3.0]])
    # sum |diff| = (2 + 3 + 0, 0 + 0 + 2) over T = 4 * 0.5 s = 2 s.
    assert metrics.torque_tv_per_s(tau, 0.5) == pytest.approx([2.5, 1.0])
    assert metrics.control_energy(tau, 0.5) == pytest.approx([3.0, 6.0])
    s = np.array([[1.0, 0.5], [0.5, 0.2], [0.001, 0.3], [0.0, 0.4]])
    rt = metrics.reaching_time(s, 0.5)
    assert rt[0] == pytest.approx(1.0) and math.isnan(rt[1])
    err = np.arange(10.0)[:, None] * np.array([[1.0, -1.0]])
    assert metrics.max_abs_error_last(err) == pytest.approx([9.0, 9.0])
    assert metrics.max_abs_error_last(err[:5]) == pytest.approx([4.0, 4.0])
    out = metrics.summarize(e, e, tau, 0 * e, 0 * e, s, 0.5)
    assert out['reaching_time'] == [1.0, None]
