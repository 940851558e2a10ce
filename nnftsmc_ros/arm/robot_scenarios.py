"""
The shipped scenarios of the URDF arms (issue 22), written by one command.

``python -m nnftsmc_ros.arm.robot_scenarios [--out DIR] [--check]`` writes (or, with
``--check``, compares) ``config/scenarios/{ur5,panda}_default.yaml`` and the held-out sets
``test/data/unseen_{ur5,panda}/*.yaml`` (doc/robots.md).

Default motion, per joint: q_d = c + A sin(w t), with c the middle of the joint's range
(UR5: the upright pose c = (0, -pi/2, 0, -pi/2, 0, 0) and A chosen by hand on its +-2 pi
joints), A = 0.6 of the half range (Panda) and w the frequency of :data:`ARMS`, lowered so
that the peak speed A w is at most half the URDF velocity limit.  The plant: a 1 kg payload at
the tool point the nominal model does not know, Coulomb friction 1 % and viscous friction
0.5 % (per rad/s) of each effort limit, disturbance d sin(dq) with d = 2 % of it.  Each file
states the largest rigid-body torque of its reference (inverse dynamics of the true arm along
q_d) as a fraction of the effort limit.
"""

import argparse
import os
import sys

import numpy as np

#: Per arm: rated payload (kg), tool point in the last joint's frame (m), default motion.
ARMS = {
    'ur5': {'rated': 5.0, 'tcp': (0.0, 0.0823, 0.0),
            'centre': (0.0, -1.5708, 0.0, -1.5708, 0.0, 0.0),
            'amplitude': (2.5, 1.4, 2.0, 2.0, 2.5, 2.5),
            'frequency': (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)},
    'panda': {'rated': 3.0, 'tcp': (0.0, 0.0, 0.2104), 'centre': None, 'range_fraction': 0.6,
              'frequency': (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)},
}

#: The largest reference torque (fraction of the effort limit) of the fast held-out scenario.
FAST_TORQUE = 0.9


def _rounded(values, digits=4):
    return [float(round(v, digits)) for v in values]


def _floor3(values):
    return np.floor(np.asarray(values) * 1000.0) / 1000.0


def default_motion(model, spec):
    """Return (centre, amplitude, frequency) arrays (n,) of the default sine per joint."""
    lo, hi = model.position_lower, model.position_upper
    if spec['centre'] is None:
        centre = 0.5 * (lo + hi)
        amplitude = spec['range_fraction'] * 0.5 * (hi - lo)
    else:
        centre, amplitude = np.array(spec['centre']), np.array(spec['amplitude'])
    amplitude = np.array(_rounded(amplitude, 3))
    frequency = _floor3(np.minimum(spec['frequency'], 0.5 * model.velocity_limit / amplitude))
    return np.array(_rounded(centre)), amplitude, np.array(_rounded(frequency, 3))


def plant_section(model, tcp, payload=0.0, com=None, friction=1.0, disturbance=1.0,
                  inertia_error=0.0):
    """Return a scenario's ``plant:`` (scales of the default friction and disturbance)."""
    effort = model.effort_limit
    out = {'payload_mass': payload,
           'payload_com': list(com if com is not None else tcp),
           'payload_inertia': [round(payload * 0.1 * 0.1 / 6.0, 6)] * 3,  # a 10 cm cube
           'viscous': _rounded(0.005 * friction * effort),
           'friction': _rounded(0.01 * friction * effort),
           'disturbance_amplitude': _rounded(0.02 * disturbance * effort)}
    if inertia_error:
        out['inertia_error'] = inertia_error
    return out


def scenario_dict(name, robot, motion, plant, description, phase=None, position=None,
                  velocity=None, second=None, model_error=0.0):
    """Return a scenario dictionary; ``second``: an optional second sine per joint."""
    centre, amplitude, frequency = motion
    n = len(centre)
    phase = phase if phase is not None else [0.0] * n
    reference = []
    for j in range(n):
        sines = [{'amplitude': float(amplitude[j]), 'frequency': float(frequency[j]),
                  'phase': float(phase[j])}]
        sines += [second[j]] if second is not None else []
        reference.append({'offset': float(centre[j]), 'sines': sines})
    if position is None:
        position = [float(centre[j] + amplitude[j] * np.sin(phase[j])) for j in range(n)]
    return {'name': name, 'description': description, 'robot': {'name': robot},
            'duration': 10.0, 'dt': 0.001,
            'initial_state': {'position': _rounded(position),
                              'velocity': velocity if velocity is not None else [0.0] * n},
            'reference': reference, 'plant': plant, 'model_error': model_error}


def reference_torque_ratio(model, data, step=0.005):
    """Return max |tau| / effort limit per joint of the true arm's inverse dynamics along q_d."""
    from .scenario import scenario_from_dict
    sc = scenario_from_dict(data)
    p = sc.robot_plant
    true = model.perturbed(p.payload_mass, p.payload_com, p.payload_inertia, p.inertia_error)
    q, dq, ddq = sc.reference.sample_array(np.arange(0.0, sc.duration, step))
    worst = np.zeros(model.n)
    for k in range(len(q)):
        worst = np.maximum(worst, np.abs(true.inverse_dynamics(q[k], dq[k], ddq[k])))
    return worst / model.effort_limit


def _numbers(values):
    return '[' + ', '.join(f'{v:g}' for v in values) + ']'


def scenario_text(data, ratio):
    """Return the YAML text of a scenario dictionary (one line per joint reference)."""
    lines = [f'name: {data["name"]}',
             f'description: "{data["description"]} (rigid-body torque of the reference at '
             f'most {ratio.max():.2f} of the effort limit)"',
             f'robot: {{name: {data["robot"]["name"]}}}',
             f'duration: {data["duration"]}', f'dt: {data["dt"]}',
             f'initial_state: {{position: {_numbers(data["initial_state"]["position"])}, '
             f'velocity: {_numbers(data["initial_state"]["velocity"])}}}',
             'reference:    # per joint, in URDF order']
    for ref in data['reference']:
        sines = ', '.join('{amplitude: %g, frequency: %g, phase: %g}' % (
            s['amplitude'], s['frequency'], s['phase']) for s in ref['sines'])
        lines.append(f'  - {{offset: {ref["offset"]:g}, sines: [{sines}]}}')
    lines.append('plant:')
    for key, value in data['plant'].items():
        lines.append(f'  {key}: {_numbers(value) if isinstance(value, list) else value}')
    lines.append(f'model_error: {data["model_error"]}')
    return '\n'.join(lines) + '\n'


def _held_out(robot, model, spec, motion):
    """Yield the held-out scenario dictionaries of ``robot``."""
    tcp, rated = spec['tcp'], spec['rated']
    centre, amplitude, frequency = motion
    lo, hi = model.position_lower, model.position_upper
    n = model.n
    sets = [
        ('payload_zero', plant_section(model, tcp), 0.0, 'no payload'),
        ('payload_rated', plant_section(model, tcp, rated), 0.0,
         f'rated payload {rated:g} kg at the tool point'),
        ('payload_offset', plant_section(model, tcp, 0.5 * rated,
                                         com=(0.05, 0.05, tcp[2] + 0.05)),
         0.0, f'payload {0.5 * rated:g} kg off the tool axis'),
        ('friction_up', plant_section(model, tcp, 1.0, friction=3.0), 0.0,
         'friction 3x (3 % Coulomb, 1.5 % viscous of the effort limits)'),
        ('disturbance_up', plant_section(model, tcp, 1.0, disturbance=3.0), 0.0,
         'disturbance 3x (6 % of the effort limits)'),
        ('model_error_plus20', plant_section(model, tcp, 1.0), 0.2, 'nominal inertias +20 %'),
        ('model_error_minus20', plant_section(model, tcp, 1.0, inertia_error=0.1), -0.2,
         'nominal inertias -20 %, true links +10 %'),
        ('initial_error', plant_section(model, tcp, 1.0), 0.0,
         'initial errors of 0.3 rad (sign alternating) and 0.5 rad/s'),
        ('fast_near_limits', plant_section(model, tcp, 0.5 * rated), 0.0,
         'amplitudes to 85 % of each range, peak speeds to 85 % of the velocity limits'),
        ('combined', plant_section(model, tcp, rated, friction=2.0, disturbance=2.0), -0.2,
         'rated payload, friction and disturbance 2x, nominal -20 %, two sines per joint'),
    ]
    for key, plant, model_error, description in sets:
        kwargs = {}
        amp, freq = amplitude, frequency
        if key == 'initial_error':
            kwargs['position'] = [float(centre[j] + 0.3 * (-1) ** j) for j in range(n)]
            kwargs['velocity'] = [0.5 * (-1) ** (j + 1) for j in range(n)]
        if key == 'fast_near_limits':
            amp = np.array(_rounded(0.85 * np.minimum(0.5 * (hi - lo), np.pi + 0.5), 3))
            amp = np.minimum(amp, np.array(_rounded(0.85 * np.minimum(hi - centre,
                                                                      centre - lo), 3)))
            freq = _floor3(0.85 * model.velocity_limit / amp)
        if key == 'combined':
            kwargs['phase'] = _rounded(np.linspace(0.0, 2.0, n), 3)
            amp = np.array(_rounded(0.7 * amplitude, 3))
            kwargs['second'] = [{'amplitude': float(round(0.2 * amplitude[j], 3)),
                                 'frequency': float(round(2.3 * frequency[j], 3)),
                                 'phase': 1.0} for j in range(n)]
        data = scenario_dict(f'unseen_{robot}_{key}', robot, (centre, amp, freq), plant,
                             f'{robot} held out: {description}', model_error=model_error,
                             **kwargs)
        while key == 'fast_near_limits' and reference_torque_ratio(model, data).max() > \
                FAST_TORQUE:
            freq = _floor3(0.95 * freq)
            data = scenario_dict(
                f'unseen_{robot}_{key}', robot, (centre, amp, freq), plant,
                f'{robot} held out: ' + description.replace(
                    'peak speeds to 85 % of the velocity limits',
                    'speeds lowered (5 % steps) until the reference torque is at most 0.9 of '
                    'the limits'), model_error=model_error, **kwargs)
        yield data


def shipped_scenarios():
    """Return [(relative path, YAML text)] of every shipped URDF-arm scenario."""
    from .urdf_model import UrdfModel
    out = []
    for robot, spec in ARMS.items():
        model = UrdfModel.load(robot)
        motion = default_motion(model, spec)
        default = scenario_dict(
            f'{robot}_default', robot, motion, plant_section(model, spec['tcp'], 1.0),
            f'{robot} default: one sine per joint over a good part of its range at up to half '
            'its velocity limit, 1 kg payload at the tool point unknown to the nominal model, '
            'friction 1 % / 0.5 % and disturbance 2 % of the effort limits')
        items = [(os.path.join('config', 'scenarios'), default)]
        items += [(os.path.join('test', 'data', f'unseen_{robot}'), d)
                  for d in _held_out(robot, model, spec, motion)]
        for folder, data in items:
            text = scenario_text(data, reference_torque_ratio(model, data))
            out.append((os.path.join(folder, data['name'] + '.yaml'), text))
    return out


def main(argv=None):
    """Write the scenarios under ``--out`` (default: the source tree), or ``--check`` them."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=root, help='folder to write into (default: %(default)s)')
    parser.add_argument('--check', action='store_true',
                        help='compare with the files under --out instead of writing')
    args = parser.parse_args(argv)
    differ = []
    for rel, text in shipped_scenarios():
        path = os.path.join(args.out, rel)
        if args.check:
            try:
                with open(path, encoding='utf-8') as f:
                    same = f.read() == text
            except OSError:
                same = False
            if not same:
                differ.append(rel)
            continue
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, 'w', encoding='utf-8') as f:
            f.write(text)
        print(path)
    for rel in differ:
        print(f'differs: {rel}', file=sys.stderr)
    return 1 if differ else 0


if __name__ == '__main__':
    sys.exit(main())
