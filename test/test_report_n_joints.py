"""The report's figures and tables for n joints (issue 22 section 2): one panel per joint."""

import os

import numpy as np
import pytest
from scenario_files import short_scenario

pytestmark = pytest.mark.unit

PANDA = tuple(f'panda_joint{j + 1}' for j in range(7))


def _episode(n_joints, ticks=400, dt=0.01, seed=0):
    """Return a synthetic n-joint Episode: sine references, small errors, a torque spike."""
    from nnftsmc_ros.control.simulate import Episode
    rng = np.random.default_rng(seed)
    t = np.arange(ticks) * dt
    phase = np.arange(n_joints) * 0.3
    qd = np.sin(t[:, None] + phase)
    dqd = np.cos(t[:, None] + phase)
    err = 0.01 * np.sin(3 * t[:, None] + phase)
    tau = 20.0 * np.sin(t[:, None] - phase) + rng.normal(0.0, 1.0, (ticks, n_joints))
    tau[0] = 300.0
    return Episode(dt, t, qd + err, dqd + err, tau, qd, dqd, err,
                   np.zeros(ticks, dtype=np.int64))


def _visible(fig):
    return [ax for ax in fig.axes if ax.axison]


def _close(figures):
    import matplotlib.pyplot as plt
    for _, fig in figures:
        plt.close(fig)


def test_seven_joints_get_one_titled_panel_each_on_a_shared_time_axis():
    """Figures 4-8 on 7 joints: a titled grid, the joints' names, fonts >= 7 pt."""
    from nnftsmc_ros.reporting import report
    laws = ('tsmc', 'nnftsmc', 'ddpg_nnftsmc')
    episodes = {name: _episode(7, seed=k) for k, name in enumerate(laws)}
    figures = report.make_figures(episodes, joint_names=PANDA)
    try:
        by_name = dict(figures)
        for name in ('fig4_positions.png', 'fig5_speeds.png'):
            fig = by_name[name]
            axes = _visible(fig)
            assert [ax.get_title(loc='left') for ax in axes] == list(PANDA), name
            assert len(fig.axes) == 8  # a 4 x 2 grid, the eighth cell switched off
            # one time axis: every panel spans the same t; each column shows its ticks
            assert len({ax.get_xlim() for ax in axes}) == 1
            labelled = [ax for ax in axes if ax.get_xlabel() == 't [s]']
            assert len(labelled) == 2 and all(
                any(t.get_visible() and t.get_text() for t in ax.get_xticklabels())
                for ax in labelled)
            # every law and the reference drawn in each panel
            for ax in axes:
                labels = {line.get_label() for line in ax.get_lines()}
                assert {report.law_label(n) for n in laws} | {'reference'} <= labels
            width, height = fig.get_size_inches() * 110
            assert width <= 1400 and height / 4 >= 200  # >= 200 px per row at the PNG's dpi
        for name in ('fig6_position_errors.png', 'fig7_speed_errors.png'):
            axes = by_name[name].axes
            assert len(axes) == 14  # linear and log per joint
            assert [axes[2 * j].get_title(loc='left') for j in range(7)] == list(PANDA)
            assert all(axes[2 * j + 1].get_yscale() == 'log' for j in range(7))
        torque = by_name['fig8_torques.png']
        assert len(torque.axes) == 7 * len(laws)  # one panel per law and joint
        titles = [ax.get_title(loc='left') for ax in torque.axes]
        assert titles == [PANDA[j] for _ in laws for j in range(7)]
        # the start-up spike (300 N m) is named inside the panel, with "off scale"
        notes = [t.get_text() for ax in torque.axes for t in ax.texts]
        assert len(notes) == 7 * len(laws) and all('off scale' in n for n in notes)
        ylabels = [torque.axes[7 * r].get_ylabel() for r in range(len(laws))]
        assert [y.split('\n')[0] for y in ylabels] == [report.law_label(n) for n in laws]
        # legible: no text smaller than 7 pt anywhere
        for _, fig in figures:
            sizes = [t.get_fontsize() for ax in fig.axes
                     for t in [ax.title, ax._left_title, ax._right_title, ax.xaxis.label,
                               ax.yaxis.label] + list(ax.texts) + ax.get_xticklabels()
                     if t.get_text()]
            assert min(sizes) >= 7
    finally:
        _close(figures)


def test_joint_names_must_match_the_joints_and_two_joints_keep_the_paper_layout():
    """A wrong count of names is refused; two joints without names: the paper's layout."""
    from nnftsmc_ros.reporting import report
    with pytest.raises(ValueError, match='6 joint names for 7 joints'):
        report.make_figures({'tsmc': _episode(7)}, joint_names=PANDA[:6])
    assert report.joint_titles(3) == ['joint 1', 'joint 2', 'joint 3']
    assert report.grid_shape(2) == (2, 1) and report.grid_shape(6) == (3, 2)
    assert report.grid_shape(7) == (4, 2)
    paper = dict(report.make_figures({'tsmc': _episode(2)}))
    named = dict(report.make_figures({'tsmc': _episode(2)}, joint_names=('a', 'b')))
    try:
        ax1, ax2 = paper['fig4_positions.png'].axes
        assert (ax1.get_ylabel(), ax2.get_ylabel()) == ('joint 1 [rad]', 'joint 2 [rad]')
        assert ax1.get_title(loc='left') == ''
        assert paper['fig8_torques.png'].axes[1].get_title(loc='left') == 'TSMC, joint 2'
        assert [ax.get_title(loc='left') for ax in named['fig4_positions.png'].axes] == [
            'a', 'b']
    finally:
        _close(list(paper.items()) + list(named.items()))


def _metrics(n):
    values = [0.001 * (j + 1) for j in range(n)]
    return {key: values for key in (
        'rms_position', 'rms_velocity', 'torque_tv_per_s', 'max_abs_torque', 'reaching_time',
        'reaching_time_stays', 'max_abs_error_last_20pct', 'control_energy')}


def test_tables_have_one_column_per_joint():
    """The report's markdown tables have one column per joint and quantity."""
    from nnftsmc_ros.reporting import report
    results = {'tsmc': _metrics(7), 'ddpg_nnftsmc': _metrics(7)}
    head = report.rms_table_md(results).splitlines()[2].split(' | ')
    assert head[1:8] == [f'E_s{j} rad' for j in range(1, 8)]
    assert head[8:14] == [f'E_v{j} rad/s' for j in range(1, 7)]
    effort = report.effort_table_md(results).splitlines()
    assert len(effort[0].split(' | ')) == 1 + 6 * 7
    assert 'energy7 N^2 m^2 s' in effort[0] and effort[-1].startswith('| DDPG-NNFTSMC | ')
    learning = report.learning_table_md({'a = 0': _metrics(7)}).splitlines()
    assert len(learning[0].split(' | ')) == 1 + 3 * 7 and 'TV7 N m/s' in learning[0]


def test_training_curve_for_seven_joints(tmp_path):
    """The training curve draws 7 joints; a wrong count of names is refused."""
    from nnftsmc_ros.reporting import report
    curve = [_metrics(7), dict(_metrics(7), rms_position=[0.0005] * 7)]
    path = report.write_training_curve(str(tmp_path / 'curve.png'), curve, joint_names=PANDA)
    assert open(path, 'rb').read(4) == b'\x89PNG'
    with pytest.raises(ValueError, match='2 joint names for 7 joints'):
        report.write_training_curve(str(tmp_path / 'x.png'), curve, joint_names=PANDA[:2])


def test_benchmark_writes_the_figures_of_a_urdf_arm(tmp_path):
    """``benchmark`` on Panda (0.2 s) writes Figures 4-8 titled with Panda's joints."""
    from nnftsmc_ros.tools import benchmark
    scenario = short_scenario(tmp_path, 'panda_default', 0.2)
    out = tmp_path / 'out'
    assert benchmark.main(['--scenario', scenario, '--controllers', 'nnftsmc',
                           '--output', str(out)]) == 0
    for name in ('fig4_positions', 'fig5_speeds', 'fig6_position_errors',
                 'fig7_speed_errors', 'fig8_torques'):
        assert (out / f'{name}.png').read_bytes()[:4] == b'\x89PNG', name
    assert os.path.isfile(out / 'nnftsmc.csv')
