"""arm_goals --render: earlier --json reports merged into the doc's Markdown table, counted."""

import json

from nnftsmc_ros.tools.arm_goals import check, LAW_NAMES, render
import pytest

pytestmark = pytest.mark.unit


def _results(ddpg_es, ddpg_tv):
    """Return {law: metrics} of 2 joints: the other laws fixed, DDPG-NNFTSMC as given."""
    out = {}
    for name in LAW_NAMES:
        es, tv = [0.01, 0.001], [100.0, 10.0]
        if name == 'tde_nnftsmc':
            es, tv = [0.002, 1e-4], [5.0, 1.0]
        if name == 'ddpg_nnftsmc':
            es, tv = ddpg_es, ddpg_tv
        out[name] = {'rms_position': es, 'rms_velocity': [0.1, 0.1], 'torque_tv_per_s': tv,
                     'diverged_at': None}
    return out


def write_parts(tmp_path, named):
    """Write one --json report of robot 'x' per (scenario name, results); return the paths."""
    parts = []
    for k, (name, results) in enumerate(named):
        report = {'robot': 'x', 'steps': None, 'scenarios': {name: {
            'results': results, 'checks': [list(c) for c in
                                           check(results, name == 'x_default')]}}}
        path = tmp_path / f'part{k}.json'
        path.write_text(json.dumps(report))
        parts.append(str(path))
    return parts


def test_render_merges_reports_and_counts_each_criterion(tmp_path):
    """Two --only parts of one robot: one table, the default first, the counts per criterion."""
    parts = write_parts(tmp_path, [('unseen_x_a', _results([0.02, 1e-4], [1.0, 0.5])),
                                   ('x_default', _results([0.0005, 1e-4], [5.0, 0.5]))])
    text = render(parts)
    lines = text.splitlines()
    assert lines[2].startswith('| x_default |') and lines[3].startswith('| unseen_x_a |')
    # x_default: below the four, 1/10 NNFTSMC (0.05 x), near TDE (1.0 x), TV (0.05 x): all PASS.
    assert '**FAIL**' not in lines[2]
    # unseen_x_a: j1 0.02 is above the four's 0.01 and 10 x TDE's 0.002.
    assert '**FAIL** j1: 0.02 ' in lines[3] and '**FAIL** j1: 10.000 x' in lines[3]
    assert 'x: **7 of 9 checks PASS** over 2 scenarios' in lines[-1]
    assert 'below_laws 1/2' in lines[-1] and 'tenth_nnftsmc 1/1' in lines[-1]
    other = tmp_path / 'other.json'
    other.write_text(json.dumps({'robot': 'y', 'steps': None, 'scenarios': {}}))
    with pytest.raises(ValueError, match='robot y'):
        render(parts + [str(other)])
