"""
A separate implementation of the paper's plant reproduces the benchmark's CSV step by step.

The reference implementation here is written independently of nnftsmc_ros.arm.dynamics:
the matrix forms of eq. 28-32 (C as the matrix of eq. 29, not the product), numpy's solver
and a textbook RK4 over the state vector.
"""

import json
import os

from nnftsmc_ros.control.simulate import read_csv
from nnftsmc_ros.tools.benchmark import main as benchmark_main
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit


def reference_plant(scenario):
    p = scenario['plant']
    k = p.get('payload_scale', 1.0)
    me, Ie, m1, l1, lc1, I1, lce = 3.0 * k, 0.4 * k, 1.0, 1.0, 0.5, 1.0 / 12.0, 1.0
    r1 = I1 + m1 * lc1 ** 2 + Ie + me * lce ** 2 + me * l1 ** 2
    r2 = Ie + me * lce ** 2
    r3, r4 = me * l1 * lce, 0.0
    e1, g = -7.0 / 12.0, 9.81
    f, d = p['friction'], p['disturbance_amplitude']

    def rhs(x, tau):
        q, dq = x[:2], x[2:]
        M = np.array([[r1 + 2 * r3 * np.cos(q[1]) + 2 * r4 * np.sin(q[1]),
                       r2 + r3 * np.cos(q[1]) + r4 * np.sin(q[1])],
                      [r2 + r3 * np.cos(q[1]) + r4 * np.sin(q[1]), r2]])
        C = np.array([[(-2 * r3 * np.sin(q[1]) + 2 * r4 * np.cos(q[1])) * dq[1],
                       (-r3 * np.sin(q[1]) + r4 * np.cos(q[1])) * dq[1]],
                      [(r3 * np.sin(q[1]) - r4 * np.cos(q[1])) * dq[0], 0.0]])
        G = np.array([r3 * g * np.cos(q[0] + q[1]) + r4 * g * np.sin(q[0] + q[1])
                      + (r1 - r2 + e1) * g * np.cos(q[0]),
                      r3 * g * np.cos(q[0] + q[1]) + r4 * g * np.sin(q[0] + q[1])])
        F = f * np.sign(dq)
        td = d * np.sin(dq)
        ddq = np.linalg.solve(M, tau - C @ dq - G - F - td)
        return np.concatenate([dq, ddq])

    def step(x, tau, dt):
        k1 = rhs(x, tau)
        k2 = rhs(x + dt / 2 * k1, tau)
        k3 = rhs(x + dt / 2 * k2, tau)
        k4 = rhs(x + dt * k3, tau)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return step


SCENARIOS = {
    'default': {},
    'heavy_multisine_error': {
        'reference': [{'offset': 0.2, 'sines': [{'amplitude': 0.6, 'frequency': 1.5,
                                                 'phase': 0.3},
                                                {'amplitude': 0.2, 'frequency': 4.0}]},
                      {'offset': -0.1, 'sines': [{'amplitude': 0.8, 'frequency': 0.7}]}],
        'plant': {'payload_scale': 1.4, 'friction': 3.5, 'disturbance_amplitude': 15.0},
        'model_error': 0.15,
        'initial_state': {'position': [0.3, -0.2], 'velocity': [0.0, 0.5]}},
}


@pytest.mark.parametrize('case', sorted(SCENARIOS))
def test_benchmark_series_reproduced_by_separate_plant(tmp_path, case):
    with open(os.path.join(os.path.dirname(__file__), '..', 'config', 'scenarios',
                           'paper_default.yaml')) as f:
        sc = yaml.safe_load(f)
    sc.update(SCENARIOS[case], name=case, duration=2.0)
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump(sc))
    out = tmp_path / 'out'
    assert benchmark_main(['--scenario', str(path), '--output', str(out), '--no-figures',
                           '--checkpoint', 'none',
                           '--controllers', 'tsmc,ntsmc,rbf_smc,nnftsmc']) == 0
    results = json.loads((out / 'results.json').read_text())
    assert results['scenario'] == case
    step = reference_plant(sc)
    dt = sc['dt']
    for name in ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc'):
        rows = read_csv(out / f'{name}.csv')
        assert rows.shape == (2000, 11)
        assert np.allclose(rows[:, 0], np.arange(2000) * dt, atol=1e-12)
        worst = 0.0
        for k in range(len(rows) - 1):
            x = step(rows[k, 1:5], rows[k, 5:7], dt)
            worst = max(worst, np.max(np.abs(x - rows[k + 1, 1:5])))
        assert worst < 1e-10, f'{name}: one-step mismatch {worst}'
        e = rows[:, 1:3] - rows[:, 7:9]
        assert np.sqrt(np.mean(e ** 2, axis=0)) == pytest.approx(
            results['controllers'][name]['rms_position'], rel=1e-12)
