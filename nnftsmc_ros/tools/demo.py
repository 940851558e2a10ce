"""
The main job (``make demo``): learn online over ROS, compare the five laws, write a report.

    demo [--episodes 4] [--output runs/<id>] [--scenario FILE] [--controllers LIST]
         [--duration S] [--no-bags]

1. Starts a ``trainer`` process from untrained actors (random init, seeded) and runs
   ``--episodes`` episodes of the scenario through the ROS graph in lockstep: ``arm_sim``,
   ``controller`` with ``ddpg_nnftsmc`` and ``learn_online`` (transitions out, weights in
   live), and a ``recorder`` writing one bag per episode.  Progress: one line per episode.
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
import os
import sys
import time

from .launch import isolate_this_process, ros_args, start_node
from .monitor import wait_for_latched
from .procs import ProcessGroup
from .ros_runner import run_ros_episode
from ..arm.scenario import default_scenario_path, load_scenario, scenario_from_dict
from ..control.controllers import LAW_NAMES
from ..control.simulate import build_law, run_episode
from ..learning.compensator import (ActorWeights, CompensatorDesign, default_checkpoint_path,
                                    load_checkpoint, load_compensator, save_checkpoint)
from ..names import TRAINER_NODE, WEIGHTS_TOPIC
from ..reporting.report import (effort_table_md, is_paper_scenario, law_label,
                                learning_table_md, paper_tables_md, write_figures,
                                write_results, write_training_curve)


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


def _say(text):
    print(text, flush=True)


def _summary(m):
    return (f'E_s = {m["rms_position"][0]:.4f} / {m["rms_position"][1]:.4f} rad, '
            f'E_v = {m["rms_velocity"][0]:.4f} / {m["rms_velocity"][1]:.4f} rad/s, '
            f'TV = {m["torque_tv_per_s"][0]:.0f} / {m["torque_tv_per_s"][1]:.0f} N m/s')


def learn_online(scenario_path, run_dir, episodes, untrained, seed, bags, log,
                 exploration=0.02, warm_updates=3000):
    """Run the online-learning episodes; return (per-episode metrics, learned checkpoint)."""
    learned = os.path.join(run_dir, 'online_compensator.npz')
    curve = []
    with ProcessGroup(output=log, log_dir=os.path.join(run_dir, 'logs')) as group:
        trainer = start_node(group, TRAINER_NODE, args=ros_args(params=[
            ('checkpoint_in', untrained), ('checkpoint_out', learned), ('seed', seed),
            ('warm_updates', warm_updates)]))
        # The first episode starts once the trainer is up (its latched weights are out): a
        # trainer still importing torch when a short run ends would never have learned.
        from std_msgs.msg import Float64MultiArray
        if not wait_for_latched(WEIGHTS_TOPIC, Float64MultiArray, 120.0, trainer.running):
            raise RuntimeError('the trainer did not come up within 120 s: '
                               + trainer.describe())
        for k in range(1, episodes + 1):
            if not trainer.running():
                raise RuntimeError('the trainer died: ' + trainer.describe())
            start = time.monotonic()
            bag = os.path.join(run_dir, 'bags', f'online_episode_{k}') if bags else None
            episode = run_ros_episode(
                scenario_path, 'ddpg_nnftsmc', bag_output=bag,
                extra_controller_params={'checkpoint': untrained, 'learn_online': True,
                                         'exploration_sigma': float(exploration)},
                workdir=os.path.join(run_dir, 'work', f'online_episode_{k}'))
            m = episode.metrics()
            m['wall_s'] = time.monotonic() - start
            m['weights_version'] = (load_checkpoint(learned)[0].version
                                    if os.path.isfile(learned) else 0)
            curve.append(m)
            _say(f'[demo] online episode {k}/{episodes}: {_summary(m)} '
                 f'(weights version {m["weights_version"]}, {m["wall_s"]:.1f} s)')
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


def learning_cases(scenario_path, untrained, learned):
    """Return headless metrics: NNFTSMC, DDPG-NNFTSMC with a = 0, untrained, online, shipped."""
    scenario = load_scenario(scenario_path)
    cases = {'NNFTSMC (switching term)': ('nnftsmc', None),
             'DDPG-NNFTSMC, a = 0 (no compensator)': ('ddpg_nnftsmc', None),
             'DDPG-NNFTSMC, untrained actors': ('ddpg_nnftsmc', untrained)}
    if learned:
        cases['DDPG-NNFTSMC, learned online in this demo'] = ('ddpg_nnftsmc', learned)
    shipped = default_checkpoint_path()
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


def write_report(run_dir, scenario_path, results, curve, cases, bags, started, argv,
                 exploration=0.0):
    """Write ``report.md`` from the numbers of this run."""
    scenario = load_scenario(scenario_path)
    paper = is_paper_scenario(scenario)
    lines = [
        '# nnftsmc_ros demo report', '',
        f'Run `{os.path.basename(run_dir)}`, {started:%Y-%m-%d %H:%M:%S} UTC, '
        f'command `demo {" ".join(argv)}`.',
        f'Scenario `{scenario.name}` ({scenario_path}): {scenario.duration:g} s at '
        f'dt = {scenario.dt:g} s, payload {scenario.params.payload_scale:g}, friction '
        f'{scenario.params.friction:g} N m, disturbance {scenario.params.disturbance_amplitude:g}'
        f' sin(dq) N m, model error {scenario.model_error:+g}.',
        'Every run below went through the ROS graph (arm_sim and controller as separate '
        'processes, lockstep over DDS) unless it says headless.', '',
        "## The paper's Tables 4 and 5, ours beside theirs" if paper else
        "## Tables 4 and 5 (ours; not the paper's scenario)", '',
        'The paper does not state its trajectory or initial state; ours is the default '
        'scenario (q_d = sin t on both joints from rest at 0). Its numbers are context, the '
        'comparison between our rows is the result.', '',
        paper_tables_md(results, paper=paper), '',
        '## Chattering, reaching time, steady error, effort', '',
        'Chattering is the torque total variation per second, sum |tau_k - tau_k-1| / T; '
        "peak tau = max |tau_k|. Reaching times, in the law's own s: t_enter = first t with "
        '|s| < 0.01, t_stay = the t after which |s| stays below 0.01 to the end (n/a: it '
        'leaves the band again).', '',
        effort_table_md(results), '']
    if curve:
        lines += ['## Online learning over ROS', '',
                  'Episodes of the scenario with `ddpg_nnftsmc`, `learn_online: true`: the '
                  'controller sends transitions to the trainer, the trainer sends versioned '
                  'weights back live (transient local), starting from untrained actors. The '
                  'episodes run with the exploration noise of eq. 27 on the action (std '
                  f'{exploration:g} of a_max), which is most of their torque variation; the '
                  'comparison above runs the learned actors without it.', '',
                  learning_table_md({f'episode {k + 1} (weights v{m["weights_version"]})': m
                                     for k, m in enumerate(curve)}), '',
                  '![training curve](training_curve.png)', '']
    lines += ['## What learning adds (headless, same scenario)', '',
              learning_table_md(cases), '', "## Figures (the paper's Figures 4-8)", '']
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
    parser.add_argument('--episodes', type=int, default=4, help='online-learning episodes')
    parser.add_argument('--output', default=None, help='run directory (default runs/<id>)')
    parser.add_argument('--scenario', default=None, help='scenario YAML (default: the paper)')
    parser.add_argument('--duration', type=float, default=None,
                        help='override the scenario duration, s (short runs)')
    parser.add_argument('--controllers', default=','.join(LAW_NAMES),
                        help='laws to compare (default: all five)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the untrained actors')
    parser.add_argument('--no-bags', action='store_true', help='do not record bags')
    parser.add_argument('--exploration', type=float, default=0.02,
                        help='exploration noise std on the normalised action (eq. 27)')
    parser.add_argument('--warm-updates', type=int, default=3000,
                        help="trainer's supervised warm-start steps before DDPG")
    argv = list(sys.argv[1:] if argv is None else argv)
    ns = parser.parse_args(argv)
    controllers = [c.strip() for c in ns.controllers.split(',') if c.strip()]
    bad = [c for c in controllers if c not in LAW_NAMES]
    if bad or ns.episodes < 0:
        parser.error(f'unknown controllers {bad}' if bad else '--episodes must be >= 0')
    started = datetime.datetime.now(datetime.timezone.utc)
    run_dir = os.path.abspath(ns.output or os.path.join('runs', f'{started:%Y%m%d-%H%M%S}'))
    os.makedirs(os.path.join(run_dir, 'bags'), exist_ok=True)
    t0 = time.monotonic()
    isolate_this_process()  # its own waits talk to the nodes it starts
    try:
        scenario_path = prepare_scenario(ns.scenario, ns.duration, run_dir)
        _say(f'[demo] writing to {run_dir}')
        log = open(os.path.join(run_dir, 'demo.log'), 'w', encoding='utf-8')
        with log:
            curve, learned = [], None
            untrained = os.path.join(run_dir, 'untrained_compensator.npz')
            save_checkpoint(untrained, ActorWeights.random(CompensatorDesign(), seed=ns.seed),
                            {'what': 'untrained actors (random init)', 'seed': ns.seed})
            if ns.episodes:
                _say(f'[demo] learning online over ROS: {ns.episodes} episodes')
                curve, learned = learn_online(scenario_path, run_dir, ns.episodes, untrained,
                                              ns.seed, not ns.no_bags, log, ns.exploration,
                                              ns.warm_updates)
            checkpoint = learned or default_checkpoint_path() or ''
            _say(f'[demo] comparing {", ".join(controllers)} over ROS')
            results, episodes = compare_laws(scenario_path, run_dir, controllers, checkpoint,
                                             not ns.no_bags)
    except KeyboardInterrupt:
        _say('[demo] interrupted: every process it started is stopped')
        return 130
    write_results(os.path.join(run_dir, 'results.json'), load_scenario(scenario_path).name,
                  results, {'mode': 'ros', 'checkpoint': checkpoint,
                            'online_learning': curve})
    write_figures(run_dir, episodes)
    if curve:
        write_training_curve(os.path.join(run_dir, 'training_curve.png'), curve,
                             'online episode', 'DDPG-NNFTSMC learning online over ROS')
    cases = learning_cases(scenario_path, untrained, learned)
    with open(os.path.join(run_dir, 'learning.json'), 'w', encoding='utf-8') as f:
        json.dump(cases, f, indent=2)
    bags = [] if ns.no_bags else bag_summary(run_dir)
    report = write_report(run_dir, scenario_path, results, curve, cases, bags, started, argv,
                          ns.exploration)
    _say(f'[demo] done in {time.monotonic() - t0:.0f} s; report: {report}')
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
