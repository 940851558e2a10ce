"""Metrics by hand (peak torque, reaching times), fixed law colours, figures and tables."""

import math

from nnftsmc_ros.control import metrics
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_reaching_time_first_entry_and_stays_by_hand():
    dt = 0.5
    # joint 1 enters at k = 1, leaves at k = 2..3, re-enters at k = 4 and stays;
    # joint 2 enters at k = 2 and leaves again at the last tick (never settles).
    s = np.array([[1.0, 0.5],
                  [0.005, 0.2],
                  [0.02, -0.001],
                  [-0.5, 0.003],
                  [-0.009, 0.0],
                  [0.0, 0.0],
                  [0.001, 0.2]])
    first = metrics.reaching_time(s, dt)
    stays = metrics.reaching_time_stays(s, dt)
    assert first == pytest.approx([0.5, 1.0])
    assert metrics.reaching_time_first(s, dt) == pytest.approx(first)
    assert stays[0] == pytest.approx(2.0)
    assert math.isnan(stays[1])
    # |s| exactly at the threshold is outside the band; below from tick 0 gives 0.0
    edge = np.array([[0.0, 0.01], [0.0, 0.0]])
    assert metrics.reaching_time_stays(edge, dt) == pytest.approx([0.0, 0.5])
    # a NaN tick counts as outside the band
    gap = np.array([[0.0, 0.0], [float('nan'), 0.0], [0.0, 0.0]])
    assert metrics.reaching_time_stays(gap, dt) == pytest.approx([1.0, 0.0])
    out = metrics.summarize(s, s, s, 0 * s, 0 * s, s, dt)
    assert out['reaching_time'] == [0.5, 1.0]
    assert out['reaching_time_stays'] == [2.0, None]


def test_max_abs_torque_by_hand():
    tau = np.array([[3.0, -1.0], [-440.0, 2.0], [10.0, 1.5]])
    assert metrics.max_abs_torque(tau) == pytest.approx([440.0, 2.0])
    empty = metrics.max_abs_torque(np.empty((0, 2)))
    assert empty.shape == (2,) and np.isnan(empty).all()
    s = np.zeros((3, 2))
    out = metrics.summarize(s, s, tau, s, s, s, 0.1)
    assert out['max_abs_torque'] == [440.0, 2.0]


def _episode(n=600, dt=0.01, spike=440.0, scale=1.0, seed=0):
    """Return a synthetic Episode: a sine reference, a small error and a torque spike at 0."""
    from nnftsmc_ros.control.simulate import Episode
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    qd = np.column_stack([np.sin(t), np.sin(t)])
    dqd = np.column_stack([np.cos(t), np.cos(t)])
    err = scale * 0.01 * np.column_stack([np.sin(3 * t), np.cos(3 * t)])
    tau = 20.0 * np.column_stack([np.sin(t), np.cos(t)]) + rng.normal(0.0, 1.0, (n, 2))
    tau[0] = spike
    return Episode(dt, t, qd + err, dqd + err, tau, qd, dqd, err, np.zeros(n, dtype=np.int64))


def test_law_colours_are_fixed_per_name_and_cover_unknown_laws():
    from nnftsmc_ros.control.controllers import LAW_NAMES
    from nnftsmc_ros.reporting import report
    colours = [report.law_color(name) for name in LAW_NAMES]
    assert len(set(colours)) == len(colours)  # every law its own colour
    assert report.law_color('ddpg_nnftsmc') == report.LAW_COLORS['ddpg_nnftsmc']
    # an unknown law gets a valid colour of its own, the same on every call, and a label
    import matplotlib.colors as mcolors
    other = report.law_color('my_new_law')
    assert mcolors.is_color_like(other) and other == report.law_color('my_new_law')
    assert other not in colours
    assert report.law_label('my_new_law') == 'MY-NEW-LAW'
    assert report.law_label('rbf_smc') == 'RBF-SMC'


@pytest.mark.parametrize('subset', [('tsmc', 'nnftsmc', 'ddpg_nnftsmc'),
                                    ('ddpg_nnftsmc', 'tsmc'), ('nnftsmc', 'some_future_law')])
def test_figures_draw_every_law_in_its_fixed_colour_whatever_the_subset(subset, tmp_path):
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt
    from nnftsmc_ros.reporting import report
    episodes = {name: _episode(seed=k) for k, name in enumerate(subset)}
    figures = report.make_figures(episodes)
    try:
        assert [f for f, _ in figures] == [f for f, *_ in report.FIGURES]
        labels = {report.law_label(n): mcolors.to_hex(report.law_color(n)) for n in subset}
        for filename, fig in figures:
            seen = set()
            for ax in fig.axes:
                for line in ax.get_lines():
                    label = line.get_label()
                    if label in labels:
                        assert mcolors.to_hex(line.get_color()) == labels[label], filename
                        seen.add(label)
            assert seen == set(labels), filename
            # the legend is the figure's, outside the axes (not drawn by any panel)
            assert all(ax.get_legend() is None for ax in fig.axes), filename
        torque = dict(figures)['fig8_torques.png']
        assert len(torque.axes) == 2 * len(subset)  # one panel per law and joint
    finally:
        for _, fig in figures:
            plt.close(fig)
    if 'some_future_law' in subset:  # written once (slow on a loaded machine)
        paths = report.write_figures(str(tmp_path), episodes)
        assert [p.split('/')[-1] for p in paths] == [f for f, *_ in report.FIGURES]
        assert all((tmp_path / f).read_bytes()[:4] == b'\x89PNG' for f, *_ in report.FIGURES)


def test_start_up_spike_does_not_set_the_linear_scale_but_log_panels_show_it():
    import matplotlib.pyplot as plt
    from nnftsmc_ros.reporting import report
    episodes = {'nnftsmc': _episode(spike=440.0), 'ddpg_nnftsmc': _episode(scale=1e-3)}
    assert report.transient_time(episodes) == pytest.approx(0.05 * 5.99)  # 5 % of the run
    short = {'tsmc': _episode(n=50)}
    assert report.transient_time(short) == pytest.approx(0.05)  # at least 50 ms
    figures = dict(report.make_figures(episodes))
    try:
        for ax in figures['fig8_torques.png'].axes:
            low, high = ax.get_ylim()
            assert high < 60.0 and low > -60.0  # 440 N m at t = 0 is off scale
            assert 'off scale' in ax.get_title(loc='right')
        lin, log = figures['fig6_position_errors.png'].axes[:2]
        assert lin.get_yscale() == 'linear' and log.get_yscale() == 'log'
        # decades apart: the 1e-5 rad error stays inside the log panel's range
        assert log.get_ylim()[0] <= 1e-5 < 1e-2 <= log.get_ylim()[1]
    finally:
        for fig in figures.values():
            plt.close(fig)


def test_robust_ylim_and_envelope_by_hand():
    from nnftsmc_ros.reporting import report
    t = np.arange(100) * 0.01
    y = np.sin(t)
    y[0] = -50.0
    lo, hi, clipped = report.robust_ylim([(t, y)], 0.05, margin=0.0)
    assert clipped and lo == pytest.approx(np.sin(0.05)) and hi == pytest.approx(np.sin(0.99))
    # a transient within 1.5x of the late range is kept (nothing worth hiding)
    y[0] = -0.2
    lo, hi, clipped = report.robust_ylim([(t, y)], 0.05, margin=0.0)
    assert not clipped and lo == pytest.approx(-0.2)
    env = report.running_max_abs(np.array([0.0, -3.0, 1.0, 0.0, 0.0, 2.0]), 3)
    assert env.tolist() == [3.0, 3.0, 3.0, 1.0, 2.0, 2.0]


def test_training_curve_has_integer_episode_ticks_linear_axes_from_0_and_both_errors(tmp_path):
    """Linear y from 0: a 10 % change reads as 10 % (issue 25 item 11), the change named."""
    import matplotlib.pyplot as plt
    from nnftsmc_ros.reporting import report
    curve = [{'rms_position': [0.19 / 10 ** k, 0.07 / 10 ** k],
              'rms_velocity': [0.12 / 2 ** k, 0.1 / 2 ** k]} for k in range(5)]
    made = []
    real_close = plt.close
    plt.close = lambda fig=None: made.append(fig)
    try:
        path = report.write_training_curve(str(tmp_path / 'curve.png'), curve, 'episode')
    finally:
        plt.close = real_close
    fig = made[0]
    try:
        assert (tmp_path / 'curve.png').stat().st_size > 0 and path.endswith('curve.png')
        es, ev = fig.axes
        for ax in (es, ev):
            assert ax.get_yscale() == 'linear' and ax.get_ylim()[0] == 0.0
            assert list(ax.get_xticks()) == [1, 2, 3, 4, 5]
            assert len(ax.get_lines()) == 2
        assert 'E_s' in es.get_ylabel() and 'rad]' in es.get_ylabel()
        assert 'E_v' in ev.get_ylabel() and 'rad/s' in ev.get_ylabel()
        assert list(es.get_lines()[0].get_ydata()) == [m['rms_position'][0] for m in curve]
        assert 'j1 -100.0 %' in es.get_title() and 'j2 -93.8 %' in ev.get_title()
    finally:
        real_close(fig)


def test_table_numbers_keep_significant_digits():
    """A small non-zero value is never 0.0000 (TDE's max |e| of the last 20 %, item 11)."""
    from nnftsmc_ros.reporting import report
    assert report._fmt(0.0069) == '0.0069' and report._fmt(3.2e-05) == '3.2e-05'
    assert report._fmt(0.00032) == '0.00032' and report._fmt(0.0) == '0.0000'
    assert report._fmt(-4.5e-06) == '-4.5e-06' and report._fmt(12345.6) == '12346'
    assert report._fmt(0.04, 1) == '0.04' and report._fmt(152.34, 1) == '152.3'
    metrics = {'torque_tv_per_s': [1.0, 2.0], 'max_abs_torque': [3.0, 4.0],
               'reaching_time': [0.1, 0.2], 'reaching_time_stays': [0.3, 0.4],
               'max_abs_error_last_20pct': [2.1e-05, 7.7e-06], 'control_energy': [5.0, 6.0]}
    row = report.effort_table_md({'tde_nnftsmc': metrics}).splitlines()[-1]
    assert '| 2.1e-05 | 7.7e-06 |' in row and '0.0000' not in row


def test_fig8_says_saturated_where_the_torque_sits_at_its_limit():
    """A torque clamped to the limit (exactly +/-limit on several ticks) is saturated."""
    import matplotlib.pyplot as plt
    from nnftsmc_ros.reporting import report
    clamped = _episode()
    clamped.tau[:, 0] = np.clip(clamped.tau[:, 0] * 100.0, -400.0, 400.0)
    held = report.saturated(clamped.tau[:, 0])
    assert held.sum() == int((np.abs(clamped.tau[:, 0]) == 400.0).sum()) >= 2
    assert not report.saturated(_episode().tau[:, 0]).any()
    assert not report.saturated(np.array([1.0, -2.0, 2.0 - 1e-9])).any()
    figures = dict(report.make_figures({'ddpg_nnftsmc': clamped}))
    try:
        joint1, joint2 = figures['fig8_torques.png'].axes
        assert joint1.get_title(loc='right').startswith(
            f'saturated: |tau| = 400 N m (the limit) on {held.sum()} ticks')
        assert 'saturated' not in joint2.get_title(loc='right')
    finally:
        for fig in figures.values():
            plt.close(fig)


def test_results_table_shows_the_paper_only_on_its_scenario():
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.reporting import report
    m = {'rms_position': [0.1, 0.2], 'rms_velocity': [0.3, 0.4], 'torque_tv_per_s': [5, 6],
         'reaching_time': [0.002, None], 'reaching_time_stays': [None, 1.5],
         'max_abs_torque': [440.0, 231.0], 'max_abs_error_last_20pct': [0.01, 0.02],
         'control_energy': [7.0, 8.0]}
    with_paper = report.results_table({'tsmc': m}, paper=True)
    without = report.results_table({'tsmc': m}, paper=False)
    assert 'E_s1 paper' in with_paper and '0.6083' in with_paper
    assert 'paper' not in without and '0.6083' not in without
    for table in (with_paper, without):
        assert 'peak1 N m' in table and '440.0' in table and 't_stay2 s' in table
    assert report.is_paper_scenario(load_scenario(None))
    import dataclasses
    other = dataclasses.replace(load_scenario(None), duration=0.5)
    assert not report.is_paper_scenario(other)
    md = report.paper_tables_md({'tsmc': m}, paper=False)
    assert 'Table 4' in md and 'do not apply' in md and '0.6083' not in md
    assert '440.0' in report.effort_table_md({'tsmc': m})


def test_benchmark_prints_the_paper_columns_only_on_the_paper_scenario(tmp_path, capsys):
    import json

    from nnftsmc_ros.arm.scenario import default_scenario_path
    from nnftsmc_ros.tools import benchmark
    import yaml
    with open(default_scenario_path(), encoding='utf-8') as f:
        data = yaml.safe_load(f)
    short = dict(data, duration=0.2, name='short')
    path = tmp_path / 'short.yaml'
    path.write_text(yaml.safe_dump(short))
    assert benchmark.main(['--scenario', str(path), '--controllers', 'tsmc', '--no-figures',
                           '--output', str(tmp_path / 'short')]) == 0
    out = capsys.readouterr().out
    assert "paper's Tables 4-5 numbers do not apply" in out
    assert 'E_s1 paper' not in out and '0.6083' not in out and 't_stay1 s' in out
    results = json.loads((tmp_path / 'short' / 'results.json').read_text())
    m = results['controllers']['tsmc']
    assert len(m['max_abs_torque']) == 2 and len(m['reaching_time_stays']) == 2
    # the same content under another name and path is the paper's scenario
    same = tmp_path / 'renamed.yaml'
    same.write_text(yaml.safe_dump(dict(data, name='renamed')))
    assert benchmark.main(['--scenario', str(same), '--controllers', 'tsmc', '--no-figures',
                           '--output', str(tmp_path / 'paper')]) == 0
    out = capsys.readouterr().out
    assert 'do not apply' not in out and 'E_s1 paper' in out and '0.6083' in out


@pytest.mark.parametrize('args, words', [
    (['test/data/unseen/no_such_scenario.yaml'], 'no_such_scenario.yaml'),
    (['--checkpoint', 'no_such.npz'], "checkpoint 'no_such.npz' does not exist"),
    (['--json', '/no/such/dir/out.json'], 'cannot write --json')])
def test_ddpg_eval_bad_path_is_one_error_line_before_any_run(args, words, capsys, monkeypatch):
    from nnftsmc_ros.tools import ddpg_eval

    def no_run(*_args, **_kwargs):
        raise AssertionError('computed before checking its inputs')
    monkeypatch.setattr(ddpg_eval, 'run_case', no_run)
    monkeypatch.setattr(ddpg_eval, 'benchmark_inference', no_run)
    assert ddpg_eval.main(args) == 1
    out = capsys.readouterr()
    assert out.out == '' and out.err.count('\n') == 1
    assert out.err.startswith('ddpg_eval: error: ') and words in out.err
