"""
The main job (``make demo``): learn online over ROS, compare the five laws, write a report.

    demo [--episodes 4] [--output runs/<id>] [--scenario FILE | --robot panda]
         [--controllers LIST] [--duration S] [--quick] [--no-bags] [--from-scratch]
         [--guard closed_loop]

``--robot ur5`` / ``panda`` runs the same job on that arm's default scenario
(``config/scenarios/<robot>_default.yaml``) from its shipped checkpoint
(``checkpoints/ddpg_compensator_<robot>.npz``; none shipped: the online learning is skipped
and DDPG-NNFTSMC runs with a = 0, said in the report); the figures and tables have one panel
or column per joint, titled with the model's joint names.  ``--quick``: one online episode
of 0.5 s and the laws nnftsmc, ddpg_nnftsmc (a smoke test of the whole job).

1. Starts a ``trainer`` process from the shipped checkpoint (``--from-scratch``: from
   untrained actors, random init, seeded) with the closed-loop publication guard
   (``--guard``, default ``closed_loop``: a new actor pair is published only if headless
   rollouts on guard scenarios, drawn from the training distribution and not the demo's,
   score it not worse, :mod:`nnftsmc_ros.learning.closed_loop_guard`; no supervised warm
   start on top of the shipped checkpoint, so the updates are the DDPG phase) and runs
   ``--episodes`` episodes of the scenario through the ROS graph in lockstep: ``arm_sim``,
   ``controller`` with ``ddpg_nnftsmc`` and ``learn_online`` (transitions out, weights in
   live), and a ``recorder`` writing one bag per episode.  Progress: one line per episode
   (E_s, E_v, TV, the published version); then the checks "no episode more than 10 % worse
   than the one before" and "improved over the episodes" (:func:`episode_checks`).
2. Runs every law of ``--controllers`` through ROS on the scenario (``ddpg_nnftsmc`` with the
   actors learned online in step 1), each recorded to its own bag.
3. Writes ``runs/<id>/``: ``bags/``, ``results.json`` (the benchmark schema), the CSVs,
   Figures 4-8 and the training curve as PNG, and ``report.md`` (the paper's Tables 4 and 5
   with ours beside theirs, chattering and reaching time, what learning added).

Every process it started is stopped on return, on error and on Ctrl-C.
"""

import argparse
import datetime
import json
import math
import os
import shutil
import sys
import time

from .benchmark import figure_joint_names, shipped_checkpoint
from ..arm.scenario import default_scenario_path, load_scenario, scenario_from_dict, ScenarioError
from ..control.controllers import LAW_NAMES
from ..control.simulate import build_law, run_episode
from ..harness.launch import isolate_this_process, ros_args, start_node
from ..harness.monitor import wait_for_latched
from ..harness.procs import ProcessGroup
from ..harness.ros_runner import run_ros_episode
from ..learning.arm_design import scenario_design
from ..learning.compensator import (ActorWeights, load_checkpoint, load_compensator,
                                    save_checkpoint)
from ..names import GUARDS, TRAINER_NODE, WEIGHTS_TOPIC
from ..reporting.report import (effort_table_md, is_paper_scenario, law_label,
                                learning_table_md, paper_tables_md, write_figures,
                                write_results, write_training_curve)


#: Defaults of the options --quick shortens (an option given explicitly wins).
FULL = {'episodes': 4, 'duration': None, 'controllers': ','.join(LAW_NAMES)}
QUICK = {'episodes': 1, 'duration': 0.5, 'controllers': 'nnftsmc,ddpg_nnftsmc'}


def robot_scenario_path(robot):
    """Return the shipped default scenario of ``robot`` (paper_arm: the paper's), or None."""
    from ..package_files import find_shipped_file
    if robot == 'paper_arm':
        return default_scenario_path()
    return find_shipped_file('config/scenarios', f'{robot}_default.yaml')


def prepare_scenario(path, duration, out_dir):
    """Return the path of the scenario to run: ``path``, or a copy with another duration."""
    import yaml
    path = path or default_scenario_path()
    if duration is None:
        load_scenario(path)  # validate before anything starts
        return os.path.abspath(path)
    with open(path, 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = float(duration)
    data['name'] = f"{data.get('name', 'scenario')}_{duration:g}s"
    scenario_from_dict(data)  # validate before anything starts
    out = os.path.join(out_dir, 'scenario.yaml')
    with open(out, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return out


def write_twin(scenario_path, run_dir):
    """Write the scenario's nominal-model twin (a guard scenario) to the run; return its path."""
    import yaml
    from ..learning.closed_loop_guard import nominal_twin_dict
    with open(scenario_path, 'r', encoding='utf-8') as f:
        twin = nominal_twin_dict(yaml.safe_load(f))
    scenario_from_dict(twin)  # validate
    out = os.path.join(run_dir, 'guard_twin.yaml')
    with open(out, 'w', encoding='utf-8') as f:
        yaml.safe_dump(twin, f, sort_keys=False)
    return out


def _say(text):
    print(text, flush=True)


def _per_joint(values, digits):
    """Return the per-joint values joined by ' / ' with ``digits`` decimals."""
    return ' / '.join(f'{v:.{digits}f}' for v in values)


def _summary(m):
    return (f'E_s = {_per_joint(m["rms_position"], 4)} rad, '
            f'E_v = {_per_joint(m["rms_velocity"], 4)} rad/s, '
            f'TV = {_per_joint(m["torque_tv_per_s"], 0)} N m/s')


#: Metrics of an episode that :func:`episode_checks` compares, per joint.
CHECKED = (('rms_position', 'E_s'), ('rms_velocity', 'E_v'), ('torque_tv_per_s', 'TV'))


def episode_cost(m):
    """Return an episode's tracking cost: mean over joints of E_s / 0.01 rad + E_v / 0.1 rad/s."""
    n = len(m['rms_position'])
    return float(sum(m['rms_position'][j] / 0.01 + m['rms_velocity'][j] / 0.1
                     for j in range(n)) / float(n))


def episode_checks(curve, limit=0.10):
    """
    Return the checks of the online episodes (a JSON-able dict).

    ``worst`` is the largest ratio episode k+1 / episode k over E_s, E_v and TV of every joint
    (with where it happened); ``no_worse`` is True if it is at most 1 + ``limit``.
    ``improved`` compares the last episode's :func:`episode_cost` with the first's (the TV is
    left out: in the episodes it is that of the exploration noise).
    """
    worst = (0.0, None)
    n = len(curve[0]['rms_position']) if curve else 0
    for k in range(1, len(curve)):
        for key, name in CHECKED:
            for j in range(n):
                before, after = curve[k - 1][key][j], curve[k][key][j]
                ratio = after / before if before > 0 else float('inf')
                if ratio > worst[0]:
                    worst = (ratio, f'{name}{j + 1} episode {k + 1} vs {k}')
    first = episode_cost(curve[0]) if curve else float('nan')
    last = episode_cost(curve[-1]) if curve else float('nan')
    return {'limit': limit, 'worst_ratio': worst[0] if len(curve) > 1 else None,
            'worst_at': worst[1], 'no_worse': len(curve) < 2 or worst[0] <= 1.0 + limit,
            'cost_first': first, 'cost_last': last,
            'improvement': (first - last) / first if curve else None,
            'improved': len(curve) > 1 and last < first,
            'es_change': [(curve[-1]['rms_position'][j] - curve[0]['rms_position'][j])
                          / curve[0]['rms_position'][j] for j in range(n)] if curve else None}


def checks_text(checks):
    """Return the two check lines the demo prints."""
    worst = checks['worst_ratio']
    a = ('no episode more than {:.0f} % worse than the one before: {} (worst {})'.format(
        100 * checks['limit'], 'yes' if checks['no_worse'] else 'NO',
        f'{100 * (worst - 1):+.1f} %, {checks["worst_at"]}' if worst else 'n/a'))
    es = checks['es_change'] or [float('nan')] * 2
    b = ('improved over the episodes (cost E_s/0.01 + E_v/0.1, first -> last): {} '
         '({:.4f} -> {:.4f}, {:+.2f} %; E_s {})'.format(
             'yes' if checks['improved'] else 'NO', checks['cost_first'], checks['cost_last'],
             -100 * (checks['improvement'] or 0.0),
             ' / '.join(f'{100 * v:+.2f} %' for v in es)))
    return a, b


def _finite_json(value):
    """Return ``value`` with non-finite floats as None (results.json is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_json(v) for v in value]
    return value


def _version(path):
    return load_checkpoint(path)[0].version if os.path.isfile(path) else None


def learn_online(scenario_path, run_dir, episodes, start, seed, bags, log,
                 exploration=0.02, warm_updates=3000, guard='closed_loop', guard_params=()):
    """
    Run the online-learning episodes; return (per-episode metrics, learned checkpoint).

    ``start`` is the checkpoint the trainer and the controllers start from (the shipped one,
    or untrained actors); ``guard`` the trainer's publication guard, ``guard_params`` more
    trainer parameters (name, value).
    """
    learned = os.path.join(run_dir, 'online_compensator.npz')
    curve = []
    # A URDF arm's trainer learns that arm (its scenario_file); the paper arm's: as before.
    arm = ([('scenario_file', scenario_path)]
           if load_scenario(scenario_path).robot is not None else [])
    with ProcessGroup(output=log, log_dir=os.path.join(run_dir, 'logs')) as group:
        trainer = start_node(group, TRAINER_NODE, args=ros_args(params=[
            ('checkpoint_in', start), ('checkpoint_out', learned), ('seed', seed),
            ('warm_updates', warm_updates), ('guard', guard)] + arm + list(guard_params)))
        # The first episode starts once the trainer is up (its latched weights are out): a
        # trainer still importing torch when a short run ends would never have learned.
        from std_msgs.msg import Float64MultiArray
        if not wait_for_latched(WEIGHTS_TOPIC, Float64MultiArray, 120.0, trainer.running):
            last = [line for line in trainer.tail if 'ERROR' in line][-1:]
            raise RuntimeError(('the trainer exited: ' if not trainer.running() else
                                'the trainer did not come up within 120 s: ')
                               + trainer.describe() + ''.join(f'; {x.strip()}' for x in last))
        for k in range(1, episodes + 1):
            if not trainer.running():
                raise RuntimeError('the trainer died: ' + trainer.describe())
            t_start = time.monotonic()
            v_start = _version(learned)
            bag = os.path.join(run_dir, 'bags', f'online_episode_{k}') if bags else None
            episode = run_ros_episode(
                scenario_path, 'ddpg_nnftsmc', bag_output=bag,
                extra_controller_params={'checkpoint': start, 'learn_online': True,
                                         'exploration_sigma': float(exploration)},
                workdir=os.path.join(run_dir, 'work', f'online_episode_{k}'))
            m = episode.metrics()
            m['wall_s'] = time.monotonic() - t_start
            m['weights_version_start'] = v_start
            m['weights_version'] = _version(learned) or 0
            curve.append(m)
            _say(f'[demo] online episode {k}/{episodes}: {_summary(m)} '
                 f'(published version {v_start} -> {m["weights_version"]}, '
                 f'{m["wall_s"]:.1f} s)')
        group.stop_all()  # SIGINT: the trainer saves its last actors to ``learned``
    if not os.path.isfile(learned):
        raise RuntimeError(f'the trainer did not save {learned}')
    return curve, learned


def compare_laws(scenario_path, run_dir, controllers, checkpoint, bags):
    """Run each law through ROS; return (results, episodes)."""
    results, episodes = {}, {}
    for name in controllers:
        bag = os.path.join(run_dir, 'bags', name) if bags else None
        params = {'checkpoint': checkpoint} if name == 'ddpg_nnftsmc' else None
        episode = run_ros_episode(scenario_path, name, extra_controller_params=params,
                                  bag_output=bag, workdir=os.path.join(run_dir, 'work', name))
        episode.write_csv(os.path.join(run_dir, f'{name}.csv'))
        results[name] = episode.metrics()
        results[name]['ticks_per_second'] = episode.extra.get(
            'ticks_per_second', results[name]['ticks_per_second'])
        episodes[name] = episode
        _say(f'[demo] {law_label(name):>12s} over ROS: {_summary(results[name])} '
             f'({results[name]["ticks_per_second"]:.0f} ticks/s)')
    return results, episodes


def guard_summary(learned):
    """Return the trainer's guard counts and check times saved with ``learned`` (or {})."""
    if not learned or not os.path.isfile(learned):
        return {}
    meta = load_checkpoint(learned)[1]
    out = {k: meta.get(k) for k in ('guard', 'guard_accepted', 'guard_rejected', 'updates')}
    closed = meta.get('guard_closed_loop') or {}
    out['check_s'] = closed.get('check_s')
    out['published'] = [
        {'updates': e.get('updates'), 'phase': e.get('phase'),
         'choice': (e.get('closed_loop') or {}).get('choice'),
         'cost': (e.get('closed_loop') or {}).get('cost'),
         'cost_published': (e.get('closed_loop') or {}).get('cost_published')}
        for e in meta.get('guard_log', []) if (e.get('closed_loop') or {}).get('choice')]
    return out


def learning_cases(scenario_path, untrained, learned):
    """Return headless metrics: NNFTSMC, DDPG-NNFTSMC with a = 0, untrained, online, shipped."""
    scenario = load_scenario(scenario_path)
    cases = {'NNFTSMC (switching term)': ('nnftsmc', None),
             'DDPG-NNFTSMC, a = 0 (no compensator)': ('ddpg_nnftsmc', None),
             'DDPG-NNFTSMC, untrained actors': ('ddpg_nnftsmc', untrained)}
    if learned:
        cases['DDPG-NNFTSMC, learned online in this demo'] = ('ddpg_nnftsmc', learned)
    shipped = shipped_checkpoint(scenario)
    if shipped:
        cases['DDPG-NNFTSMC, shipped checkpoint (train --seed 0)'] = ('ddpg_nnftsmc', shipped)
    out = {}
    for label, (law, ckpt) in cases.items():
        comp = load_compensator(ckpt) if ckpt else None
        out[label] = run_episode(scenario, build_law(scenario, law, compensator=comp)).metrics()
    return out


def bag_summary(run_dir):
    """Return (bag name, message count, topics) for every bag of the run."""
    from ..bags import BagReader
    rows = []
    root = os.path.join(run_dir, 'bags')
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        counts = {}
        for item in BagReader(os.path.join(root, name)).messages():
            counts[item.topic] = counts.get(item.topic, 0) + 1
        rows.append((name, sum(counts.values()), counts))
    return rows


#: The RL stage's learning curves over 5 seeds (``rl_curves``, made offline; doc/ddpg.md).
RL_CURVES = (('rl_curves_joint1.png', 'joint 1, residual TD3 from the warm start (the v4 '
              'recipe, "RL results"): it learns a little (best 3-31 % below the start in 5 '
              'of 5 seeds)'),
             ('rl_curves_joint2.png', 'joint 2, the same runs: RL makes it worse in every '
              'seed once the behaviour-cloning weight reaches its floor (0.2), so the '
              "per-joint selection keeps joint 2's start actor"),
             ('rl_curves_pure.png', 'both joints, pure RL from untrained actors ("Pure RL '
              'from the base law")'))
#: What the RL curves' E_s is measured on, and why it is ~10x this report's E_s.
RL_CURVES_TEXT = (
    'Held-out E_s (validation arms of the training distribution, never the benchmark or '
    'unseen scenarios) against environment steps and wall time of the RL stage (both from 0, '
    'the start actor), mean and min-max over 5 seeds, as `nnftsmc rl-curves` draws them from '
    'the checkpoints of `train --rl-steps N` (commands: doc/ddpg.md). For joints 1 and 2 the '
    'held-out arms are 16 randomised arms of 2 s each that start 0.4-1.2 rad off the '
    'reference: the reaching from there dominates their RMS error, which is why their E_s '
    "(0.03-0.05 rad at the start) is about 10x this report's E_s on the default scenario, "
    'which starts on the reference. The pure-RL runs start from the base law with a = 0 '
    "(0.116 / 0.064 rad on their arms). Each figure's caption gives the change of the mean "
    "over the run. Copied from the package's doc/: this demo does not run the trainings.")


def copy_rl_curves(run_dir):
    """Copy the package's RL learning curves (source tree or share/) into the run."""
    from ..package_files import find_shipped_file
    copied = []
    for name, caption in RL_CURVES:
        path = find_shipped_file('doc', name)
        if path is not None:
            shutil.copyfile(path, os.path.join(run_dir, name))
            copied.append((name, caption))
    return copied


def scenario_text(scenario, path):
    """Return the report's line on the scenario: duration, dt and how the plant differs."""
    head = (f'Scenario `{scenario.name}` ({path}): {scenario.duration:g} s at dt = '
            f'{scenario.dt:g} s')
    if scenario.robot is None:
        p = scenario.params
        return (f'{head}, payload {p.payload_scale:g}, friction {p.friction:g} N m, '
                f'disturbance {p.disturbance_amplitude:g} sin(dq) N m, model error '
                f'{scenario.model_error:+g}.')
    r = scenario.robot_plant
    return (f'{head}, robot {scenario.robot.name} ({scenario.n} joints), payload '
            f'{r.payload_mass:g} kg, viscous friction {_quantity(r.viscous, " N m s/rad")}, '
            f'Coulomb friction {_quantity(r.friction, " N m")}, disturbance '
            f'{_quantity(r.disturbance_amplitude, " N m")} sin(dq), inertia error '
            f'{_quantity(r.inertia_error)}, nominal-model error {scenario.model_error:+g}.')


def _quantity(value, unit=''):
    """Return a plant value as text: None is the URDF's own, a list one value per joint."""
    if value is None:
        return "the URDF's"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(f'{v:g}' for v in value) + ']' + unit
    return f'{value:g}{unit}'


def write_report(run_dir, scenario_path, results, curve, cases, bags, started, argv,
                 exploration=0.0, online=None):
    """Write ``report.md`` from the numbers of this run."""
    scenario = load_scenario(scenario_path)
    paper = is_paper_scenario(scenario)
    lines = [
        '# nnftsmc_ros demo report', '',
        f'Run `{os.path.basename(run_dir)}`, {started:%Y-%m-%d %H:%M:%S} UTC, '
        f'command `demo {" ".join(argv)}`.',
        scenario_text(scenario, scenario_path),
        'Every run below went through the ROS graph (arm_sim and controller as separate '
        'processes, lockstep over DDS) unless it says headless.', '']
    lines += [line for note in (online or {}).get('notes', []) for line in (note, '')]
    lines += [
        "## The paper's Tables 4 and 5, ours beside theirs" if paper else
        "## Tables 4 and 5 (ours; not the paper's scenario)", '',
        'The paper does not state its trajectory or initial state; ours is the default '
        'scenario (q_d = sin t on both joints from rest at 0). Its numbers are context, the '
        'comparison between our rows is the result.' if scenario.robot is None else
        f'Joints 1-{scenario.n} are {", ".join(scenario.robot.joint_names)} (URDF order).',
        '', paper_tables_md(results, paper=paper), '',
        '## Chattering, reaching time, steady error, effort', '',
        'Chattering is the torque total variation per second, sum |tau_k - tau_k-1| / T; '
        "peak tau = max |tau_k|. Reaching times, in the law's own s: t_enter = first t with "
        '|s| < 0.01, t_stay = the t after which |s| stays below 0.01 to the end (n/a: it '
        'leaves the band again).', '',
        effort_table_md(results), '']
    if curve:
        online = online or {}
        checks = episode_checks(curve)
        n = len(curve[0]['rms_position'])

        def head(name):
            return ' / '.join(f'{name}{j + 1}' for j in range(n))

        rows = [f'| episode | published version before -> after | {head("E_s")} rad | '
                f'{head("E_v")} rad/s | {head("TV")} N m/s | cost | vs previous (worst '
                'metric) |', '|---|---|---|---|---|---|---|']
        for k, m in enumerate(curve):
            worst = ''
            if k:
                ratios = [m[key][j] / curve[k - 1][key][j] for key, _ in CHECKED
                          for j in range(n) if curve[k - 1][key][j] > 0]
                worst = f'{100 * (max(ratios) - 1):+.1f} %'
            rows.append(
                f'| {k + 1} | {m.get("weights_version_start")} -> {m["weights_version"]} | '
                f'{_per_joint(m["rms_position"], 5)} | {_per_joint(m["rms_velocity"], 4)} | '
                f'{_per_joint(m["torque_tv_per_s"], 0)} | {episode_cost(m):.4f} | {worst} |')
        guard = online.get('guard') or {}
        lines += ['## Online learning over ROS', '',
                  'Episodes of the scenario with `ddpg_nnftsmc`, `learn_online: true`: the '
                  'controller sends transitions to the trainer, the trainer sends versioned '
                  'weights back live (transient local), starting from '
                  f'{online.get("start_label", "the given actors")}, publication guard '
                  f'`{guard.get("guard", "?")}`. ' + (
                      'The episodes run with the exploration noise of eq. 27 on the action '
                      f'(std {exploration:g} of a_max), which is most of their torque '
                      'variation; the comparison above runs the learned actors without it.'
                      if exploration > 0 else 'The episodes run without exploration noise '
                      '(`--exploration 0`): each is the deployed actor of its time.'), '',
                  '\n'.join(rows), '',
                  'cost = mean over the joints of E_s / 0.01 rad + E_v / 0.1 rad/s; "vs '
                  'previous" = the largest increase over E_s, E_v, TV of '
                  f'{"both joints" if n == 2 else "every joint"}; the '
                  'versions are those saved in `checkpoint_out` before and after the '
                  'episode (one published while an episode starts may show as its "after" '
                  'although the episode runs it from the start).', '']
        lines += [f'- {text}' for text in checks_text(checks)]
        if guard:
            timing = guard.get('check_s') or {}
            lines += [f'- guard: accepted {guard.get("guard_accepted")} / rejected '
                      f'{guard.get("guard_rejected")} checks per joint over '
                      f'{guard.get("updates")} updates'
                      + (f'; a closed-loop check took {timing.get("mean", 0):.2f} s on mean, '
                         f'{timing.get("max", 0):.2f} s at most ({timing.get("checks")} '
                         'checks)' if timing else '')]
            for e in guard.get('published', []):
                lines.append(f'  - update {e["updates"]} ({e["phase"]}): {e["choice"]}, '
                             f'guard cost {e["cost"]:.4f} vs {e["cost_published"]:.4f} '
                             'published')
        lines += ['', '![training curve](training_curve.png)', '',
                  'The training curve has linear axes from 0 (a change reads as its size); '
                  'its panel titles give the change from the first to the last episode.', '']
    lines += ['## What learning adds (headless, same scenario)', '',
              learning_table_md(cases), '']
    curves = copy_rl_curves(run_dir) if scenario.robot is None else []
    if curves:
        lines += ['## Learning curves of the RL stage (5 seeds; made offline, not by this run)',
                  '', RL_CURVES_TEXT, '']
        lines += [f'![{caption}]({name})' for name, caption in curves] + ['']
    lines += ["## Figures (the paper's Figures 4-8)", '']
    for name in ('fig4_positions', 'fig5_speeds', 'fig6_position_errors', 'fig7_speed_errors',
                 'fig8_torques'):
        lines.append(f'![{name}]({name}.png)')
    if bags:
        lines += ['', '## Bags (rosbag2, MCAP)', '',
                  '| bag | messages | topics |', '|---|---|---|']
        for name, total, counts in bags:
            topics = ', '.join(f'{t} {n}' for t, n in sorted(counts.items()))
            lines.append(f'| bags/{name} | {total} | {topics} |')
    lines += ['', 'Deviations from the paper: see the README, section "Deviations from the '
              'paper".', '']
    path = os.path.join(run_dir, 'report.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines))
    return path


def main(argv=None):
    """Run the demo; return 0 on success."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n')[1])
    parser.formatter_class = HelpFormatter
    parser.add_argument('--episodes', type=int, default=None,
                        help='online-learning episodes (default 4; --quick: 1)')
    parser.add_argument('--output', default=None, help='run directory (default runs/<id>)')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--scenario', default=None, help='scenario YAML (default: the paper)')
    where.add_argument('--robot', default=None,
                       help="the arm's default scenario, config/scenarios/<robot>_default.yaml "
                       "(paper_arm: the paper's; ur5, panda), its shipped checkpoint "
                       'checkpoints/ddpg_compensator_<robot>.npz')
    parser.add_argument('--duration', type=float, default=None,
                        help=f'override the scenario duration, s (short runs; --quick: '
                        f'{QUICK["duration"]:g})')
    parser.add_argument('--controllers', default=None,
                        help=f'laws to compare (default: all six; --quick: '
                        f'{QUICK["controllers"]})')
    parser.add_argument('--quick', action='store_true',
                        help='a short run of the whole job (a smoke test): '
                        f'{QUICK["episodes"]} online episode of {QUICK["duration"]:g} s, '
                        f'the laws {QUICK["controllers"]}; any of these options given '
                        'explicitly wins')
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the trainer (and of the untrained actors)')
    parser.add_argument('--from-scratch', action='store_true',
                        help='learn online from untrained actors, not the shipped checkpoint')
    parser.add_argument('--guard', default='closed_loop', choices=GUARDS,
                        help="the trainer's publication guard")
    parser.add_argument('--no-guard-twin', action='store_true',
                        help='closed_loop: no nominal-model twin of the scenario among the '
                        'guard scenarios (only the draws)')
    parser.add_argument('--guard-draws', type=int, default=None,
                        help="closed_loop: guard scenarios drawn (default: the trainer's, 8)")
    parser.add_argument('--guard-scenario-tolerance', type=float, default=None,
                        help='closed_loop: slack per guard scenario and joint cost '
                        "(default: the trainer's, 0.2)")
    parser.add_argument('--guard-window', type=float, default=None,
                        help="closed_loop: s per guard rollout (default: the trainer's, 2)")
    parser.add_argument('--guard-metric-tolerance', type=float, default=0.05,
                        help='closed_loop: slack on each of E_s, E_v, TV on the scenario '
                        "files, i.e. the twin (the trainer's default is 0.1; twin and plant "
                        'ratios differ by up to ~3 points, and an episode may be at most '
                        '10 %% worse)')
    parser.add_argument('--no-bags', action='store_true', help='do not record bags')
    parser.add_argument('--exploration', type=float, default=0.0,
                        help='exploration noise std on the normalised action during the '
                        'online episodes (eq. 27; 0: the episodes run the deployed actor)')
    parser.add_argument('--warm-updates', type=int, default=None,
                        help="trainer's supervised warm-start steps before DDPG (default: 0 "
                        'from the shipped checkpoint, which is warm-started already: the '
                        'episodes run the DDPG phase, eq. 23-26; 3000 with --from-scratch)')
    argv = list(sys.argv[1:] if argv is None else argv)
    ns = parser.parse_args(argv)
    for name, value in (QUICK if ns.quick else FULL).items():
        if getattr(ns, name) is None:
            setattr(ns, name, value)
    if ns.robot is not None:
        ns.scenario = robot_scenario_path(ns.robot)
        if ns.scenario is None:
            parser.error(f'no default scenario for robot {ns.robot!r} (config/scenarios/'
                         f'{ns.robot}_default.yaml): give --scenario FILE')
    if ns.warm_updates is None:
        ns.warm_updates = 3000 if ns.from_scratch else 0
    if ns.warm_updates < 0:
        parser.error('--warm-updates must be >= 0')
    controllers = [c.strip() for c in ns.controllers.split(',') if c.strip()]
    bad = [c for c in controllers if c not in LAW_NAMES]
    if bad or ns.episodes < 0:
        parser.error(f'unknown controllers {bad}' if bad else '--episodes must be >= 0')
    try:
        scenario = load_scenario(ns.scenario or default_scenario_path())
    except ScenarioError as exc:
        parser.error(str(exc))
    shipped = shipped_checkpoint(scenario)
    notes = []
    if not shipped and scenario.robot is None and not ns.from_scratch:
        parser.error('no shipped checkpoint (checkpoints/ddpg_compensator.npz): use '
                     '--from-scratch')
    if not shipped and not ns.from_scratch:
        notes.append(f'No checkpoint is shipped for {scenario.robot.name} '
                     f'(checkpoints/ddpg_compensator_{scenario.robot.name}.npz): the online '
                     'learning, which starts from it, is skipped (`--from-scratch` learns '
                     'from untrained actors), and DDPG-NNFTSMC runs with a = 0 (no '
                     'compensator) in the comparison below.')
        ns.episodes = 0
    if scenario.robot is not None and ns.guard == 'closed_loop' and ns.guard_draws is None:
        ns.guard_draws = 0  # the guard's draws are the paper arm's: only the arm's twin
    guard_params = [(name, value) for name, value in (('guard_draws', ns.guard_draws),
                                                      ('guard_window', ns.guard_window),
                                                      ('guard_scenario_tolerance',
                                                       ns.guard_scenario_tolerance),
                                                      ('guard_metric_tolerance',
                                                       ns.guard_metric_tolerance))
                    if value is not None]
    started = datetime.datetime.now(datetime.timezone.utc)
    run_dir = os.path.abspath(ns.output or os.path.join('runs', f'{started:%Y%m%d-%H%M%S}'))
    os.makedirs(os.path.join(run_dir, 'bags'), exist_ok=True)
    t0 = time.monotonic()
    isolate_this_process()  # its own waits talk to the nodes it starts
    try:
        scenario_path = prepare_scenario(ns.scenario, ns.duration, run_dir)
        _say(f'[demo] writing to {run_dir}')
        if ns.guard == 'closed_loop' and not ns.no_guard_twin:
            guard_params.append(('guard_scenarios', [write_twin(scenario_path, run_dir)]))
        log = open(os.path.join(run_dir, 'demo.log'), 'w', encoding='utf-8')
        with log:
            curve, learned = [], None
            untrained = os.path.join(run_dir, 'untrained_compensator.npz')
            save_checkpoint(untrained, ActorWeights.random(scenario_design(scenario), seed=ns.seed,
                                                           n_joints=scenario.n),
                            {'what': 'untrained actors (random init)', 'seed': ns.seed})
            start = untrained if ns.from_scratch or not shipped else os.path.abspath(shipped)
            label = (f'untrained actors (random init, seed {ns.seed})' if ns.from_scratch
                     else 'the shipped checkpoint (checkpoints/'
                     f'{os.path.basename(shipped)})' if shipped else 'none')
            online = {'start': start, 'start_label': label, 'notes': notes}
            for note in notes:
                _say(f'[demo] {note}')
            if ns.episodes:
                _say(f'[demo] learning online over ROS: {ns.episodes} episodes from '
                     f'{online["start_label"]}, guard {ns.guard}, warm start '
                     f'{ns.warm_updates} updates')
                curve, learned = learn_online(scenario_path, run_dir, ns.episodes, start,
                                              ns.seed, not ns.no_bags, log, ns.exploration,
                                              ns.warm_updates, ns.guard, guard_params)
                online['guard'] = guard_summary(learned)
                online['checks'] = episode_checks(curve)
                for text in checks_text(online['checks']):
                    _say(f'[demo] {text}')
            checkpoint = learned or shipped or ''
            _say(f'[demo] comparing {", ".join(controllers)} over ROS')
            results, episodes = compare_laws(scenario_path, run_dir, controllers, checkpoint,
                                             not ns.no_bags)
    except KeyboardInterrupt:
        _say('[demo] interrupted: every process it started is stopped')
        return 130
    write_results(os.path.join(run_dir, 'results.json'), load_scenario(scenario_path).name,
                  results, {'mode': 'ros', 'checkpoint': checkpoint,
                            'online_learning': curve,
                            'online': _finite_json({k: v for k, v in online.items()
                                                    if k != 'start_label'})})
    names = figure_joint_names(scenario)
    write_figures(run_dir, episodes, names)
    if curve:
        write_training_curve(os.path.join(run_dir, 'training_curve.png'), curve,
                             'online episode', 'DDPG-NNFTSMC learning online over ROS', names)
    cases = learning_cases(scenario_path, untrained, learned)
    with open(os.path.join(run_dir, 'learning.json'), 'w', encoding='utf-8') as f:
        json.dump(cases, f, indent=2)
    bags = [] if ns.no_bags else bag_summary(run_dir)
    report = write_report(run_dir, scenario_path, results, curve, cases, bags, started, argv,
                          ns.exploration, online)
    _say(f'[demo] done in {time.monotonic() - t0:.0f} s; report: {report}')
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
