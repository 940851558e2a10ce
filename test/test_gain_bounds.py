"""The measured gain bounds: refused beyond, accepted and stable at the bound, documented."""

import os
import re

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import (DEFAULT_GAINS, GAIN_BOUNDS, GAIN_SUM_BOUNDS,
                                             validate_gains)
from nnftsmc_ros.control.gain_sweep import edge, nice_values, run
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
import pytest

pytestmark = pytest.mark.unit

DOC = os.path.join(os.path.dirname(__file__), '..', 'doc', 'ros_graph.md')
#: Bounds that are not stability edges (compute time; numeric range of |e1|^gamma).
NOT_STABILITY = {('rbf_smc', 'nodes'), ('nnftsmc', 'gamma'), ('ddpg_nnftsmc', 'gamma')}
ENTRIES = [(law, key, side, value) for law, bounds in GAIN_BOUNDS.items()
           for key, pair in bounds.items() for side, value in zip(('low', 'high'), pair)
           if value is not None]


@pytest.fixture(scope='module')
def scenario():
    return load_scenario()


def test_defaults_inside_the_bounds():
    for law, gains in DEFAULT_GAINS.items():
        assert validate_gains(law, gains) == validate_gains(law)
        for key, (lo, hi) in GAIN_BOUNDS.get(law, {}).items():
            assert (lo is None or lo <= gains[key]) and (hi is None or gains[key] <= hi)


@pytest.mark.parametrize('law, key, side, value', ENTRIES)
def test_bound_refused_beyond_and_accepted_at(law, key, side, value):
    assert validate_gains(law, {key: value})[key] == value
    beyond = value * (0.9 if side == 'low' else 1.1) + (0 if side == 'low' else 1)
    if key == 'nodes':
        beyond = int(beyond)
    with pytest.raises(ValueError, match=f'{law}.{key} = .* is outside .* measured') as info:
        validate_gains(law, {key: beyond})
    assert '\n' not in str(info.value)


def test_the_issue_values_are_refused():
    for law, key, value in (('nnftsmc', 'kd', 1e6), ('nnftsmc', 'kd', 3000.0),
                            ('rbf_smc', 'nodes', 10**6)):
        with pytest.raises(ValueError, match=key):
            validate_gains(law, {key: value})
    with pytest.raises(ValueError, match='whole number'):
        validate_gains('rbf_smc', {'nodes': 7.5})
    for law, sums in GAIN_SUM_BOUNDS.items():
        for keys, most in sums:
            with pytest.raises(ValueError, match=r'Lambda \+ epsilon'):
                validate_gains(law, {k: most * 0.6 for k in keys})
            assert validate_gains(law, {k: most / len(keys) for k in keys})


@pytest.mark.parametrize('law, key, side, value',
                         [e for e in ENTRIES if (e[0], e[1]) not in NOT_STABILITY])
def test_stable_at_the_bound(scenario, law, key, side, value):
    """At every bound the headless loop on the default scenario is stable (as measured)."""
    comp = None
    if law == 'ddpg_nnftsmc' and default_checkpoint_path():
        comp = load_compensator(default_checkpoint_path())
    stable, err, tau = run(scenario, law, validate_gains(law, {key: value}), comp)
    assert stable, (err, tau)


def test_beyond_the_measured_edge_is_unstable(scenario):
    """What the bounds keep out: kd = 3000 diverges (headless, 8 ticks), tsmc kd = 400 too."""
    for law, key, value in (('nnftsmc', 'kd', 3000.0), ('tsmc', 'kd', 400.0)):
        gains = validate_gains(law, {key: value}, bounds={})
        assert not run(scenario, law, gains)[0]


def test_sweep_finds_the_kd_edge(scenario):
    bad = edge(scenario, 'nnftsmc', 'kd', rel=0.1)
    assert 2000.0 < bad < 2700.0  # measured: 2348
    assert GAIN_BOUNDS['nnftsmc']['kd'][1] <= 0.8 * bad
    assert list(nice_values(245.0, 160.0)) == [200.0]
    assert list(nice_values(1.3, 10.0)) == [1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]


def test_bounds_are_documented():
    with open(DOC, 'r', encoding='utf-8') as f:
        doc = f.read()
    section = doc[doc.index('## Gain bounds'):doc.index('## Watchdog')]
    for law, key, side, value in ENTRIES:
        rows = [re.split(r'(?<!\\)\|', line) for line in section.splitlines()
                if line.startswith('|')]
        row = [cells for cells in rows if f'`{law}.{key}`' in cells[1]]
        assert row, f'{law}.{key}'
        assert f'{value:,g}' in row[0][4] or f'{value:g}' in row[0][4], (law, key, value)
