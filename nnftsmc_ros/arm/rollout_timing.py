"""
What a simulated arm-step costs for training rollouts (issue 22 section 4), printed as a table.

``python -m nnftsmc_ros.arm.rollout_timing [--robot panda] [--steps 200]`` times, per arm-step
(one RK4 step of one arm at dt = 1 ms, zero torque on a moving arm), the options installed
here: one :class:`.robot_plant.RobotPlant` stepped in a Python loop, a
:class:`.robot_plant.BatchRobotPlant` of K arms of one true model (``pin.abaInParallel``, one
thread, RK4 arithmetic vectorised), of 8 payloads dealt over 64 arms (training's draw:
``learning.training``'s ``payload_groups``) and of K different payloads (an ABA call per
arm), the floor of four bare ``pin.aba`` calls, the pinocchio calls of one headless control
tick (the plant's four ABA, the law's CRBA and non-linear effects: the floor of the tick,
doc/speed.md), and today's numpy ``BatchPlant`` of the paper's arm for comparison.  Each
figure is the best of ``--repeats`` runs, in wall time and in the process's CPU time (on a
loaded machine wall time includes the waits for a core: the load average is printed beside
them).

MuJoCo (optional, not a dependency: ``pip install mujoco`` in a venv of its own; skipped
with a one-line note when it does not import) is timed on the same arm built from the same
URDF (:func:`mujoco_model`: visual and collision geometry dropped, the locked joints of
:data:`.urdf_model.ROBOTS` made fixed, one motor per joint, RK4 at the same dt): K = 64 arms
open loop (``mujoco.rollout``, one thread; the steps of a whole rollout in one call; also
with 64 models of different payloads, the last body's mass), closed
loop (one ``rollout`` call of one step per control tick, the policy in Python between two
calls, as training steps), and ``mj_step`` per arm in a Python loop.  Its forward dynamics
are checked against ``pin.aba`` first (the largest difference is printed).  MuJoCo's arm
has no d sin(dq) disturbance (eq. 32) and a Coulomb friction of its own (a constraint,
not f sgn(dq)): timed here without friction, disturbance or payload.
"""

import argparse
import os
import time

import numpy as np


def _best(fn, repeats):
    """Return the best (wall, CPU) seconds of ``repeats`` runs of ``fn``."""
    wall = cpu = float('inf')
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    return np.array([wall, cpu])


def measure(robot='panda', steps=200, repeats=3, batch_sizes=(1, 16, 64, 256)):
    """Return [(option, (wall, CPU) microseconds per arm-step)] for ``robot``."""
    import pinocchio as pin
    from .dynamics import ArmParameters, BatchPlant
    from .robot_plant import BatchRobotPlant, RobotPlant, RobotPlantParameters
    from .urdf_model import UrdfModel
    model = UrdfModel.load(robot)
    params = RobotPlantParameters(payload_mass=1.0, disturbance_amplitude=1.0)
    q0, dq0 = model.neutral() + 0.2, np.linspace(-0.5, 0.5, model.n)
    rows = []
    plant = RobotPlant(model, params)
    zero = np.zeros(model.n)

    def single():
        plant.reset(q0, dq0)
        for _ in range(steps):
            plant.step_joints(zero)
    rows.append(('RobotPlant.step_joints, one arm', _best(single, repeats) / steps))
    cases = [(f'BatchRobotPlant, K = {k}, one model', [params] * k) for k in batch_sizes]
    cases.append(('BatchRobotPlant, K = 64, 8 payloads (training: 8 groups of 8)',
                  [RobotPlantParameters(payload_mass=0.05 * (i % 8), disturbance_amplitude=1.0)
                   for i in range(64)]))
    cases.append(('BatchRobotPlant, K = 64, 64 payloads (loop)',
                  [RobotPlantParameters(payload_mass=0.05 * i, disturbance_amplitude=1.0)
                   for i in range(64)]))
    for name, arms in cases:
        batch = BatchRobotPlant(model, arms)
        k = len(arms)
        tau = np.zeros((k, model.n))

        def batched():
            batch.reset(np.tile(q0, (k, 1)), np.tile(dq0, (k, 1)))
            for _ in range(steps):
                batch.step(tau)
        rows.append((name, _best(batched, repeats) / (steps * k)))
    m, d = model.model, model.data

    def floor():
        for _ in range(steps):
            for _ in range(4):
                pin.aba(m, d, q0, dq0, zero)
    rows.append(('4 bare pin.aba calls (floor)', _best(floor, repeats) / steps))

    def tick_floor():
        for _ in range(steps):
            for _ in range(4):
                pin.aba(m, d, q0, dq0, zero)
            pin.crba(m, d, q0)
            pin.nonLinearEffects(m, d, q0, dq0)
    rows.append(("4 ABA + CRBA + NLE (a headless tick's pinocchio calls)",
                 _best(tick_floor, repeats) / steps))
    k = 256
    paper = BatchPlant([ArmParameters()] * k)
    tau2 = np.zeros((k, 2))

    def paper_batch():
        for _ in range(steps):
            paper.step(tau2)
    rows.append((f'paper arm numpy BatchPlant, K = {k} (today)',
                 _best(paper_batch, repeats) / (steps * k)))
    return [(name, tuple(seconds * 1e6)) for name, seconds in rows]


def mujoco_model(model, dt=0.001):
    """
    Return a MuJoCo ``MjModel`` of the URDF arm ``model`` (a :class:`.urdf_model.UrdfModel`).

    Inertias only (visual and collision elements removed: no contacts), the joints that
    :data:`.urdf_model.ROBOTS` locks made fixed, no URDF ``<dynamics>``, one motor per joint
    in ``model.joint_names`` order (ctrl = torque, N m; MuJoCo clamps it to the URDF's effort
    limit), integrator RK4, timestep ``dt`` s.  Raises ImportError without mujoco.
    """
    import xml.etree.ElementTree as ET
    import mujoco
    from .urdf_model import ROBOTS
    root = ET.parse(model.urdf_path).getroot()
    locked = ROBOTS.get(model.name, ('', ()))[1]
    for link in root.iter('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    for joint in root.iter('joint'):
        if joint.get('name') in locked:
            joint.set('type', 'fixed')
        for element in joint.findall('dynamics'):
            joint.remove(element)
    compiler = ET.SubElement(ET.SubElement(root, 'mujoco'), 'compiler')
    compiler.attrib.update(fusestatic='false', balanceinertia='false')
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding='unicode'))
    for name in model.joint_names:
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    spec.option.timestep = float(dt)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    return spec.compile()


def mujoco_rows(model, steps, repeats, arms=64, dt=0.001):
    """
    Return (rows as :func:`measure`'s, note): MuJoCo's arm-step on ``arms`` arms.

    ``note`` gives MuJoCo's version and the largest |ddq_MuJoCo - ddq_ABA| (rad/s^2) over
    20 random states within the limits; no rows (and the note says why) without mujoco.
    """
    try:
        import mujoco
        from mujoco import rollout
    except ImportError as exc:
        return [], f'MuJoCo not timed: it does not import here ({exc})'
    pin = model.pin
    m = mujoco_model(model, dt)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        q = np.clip(model.neutral() + rng.normal(0.0, 0.3, model.n), model.position_lower,
                    model.position_upper)
        dq, tau = rng.normal(0.0, 1.0, model.n), rng.uniform(-0.5, 0.5, model.n)
        tau *= model.effort_limit
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, dq, tau
        mujoco.mj_forward(m, d)
        ddq = pin.aba(model.model, model.data, q, dq, tau)
        worst = max(worst, float(np.max(np.abs(d.qacc - ddq))))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    q0, dq0 = model.neutral() + 0.2, np.linspace(-0.5, 0.5, model.n)
    d.qpos[:], d.qvel[:], d.ctrl[:] = q0, dq0, 0.0
    mujoco.mj_forward(m, d)
    start = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, start, spec)
    starts = np.tile(start, (arms, 1))
    zero = np.zeros((arms, 1, m.nu))
    rows = []

    def open_loop():
        rollout.rollout(m, d, starts, np.zeros((arms, steps, m.nu)), nstep=steps)
    rows.append((f'MuJoCo rollout, K = {arms}, open loop ({steps} steps a call)',
                 _best(open_loop, repeats) / (steps * arms)))
    models = []
    for i in range(arms):  # a payload of its own per arm: the last body's mass, 0.05 kg steps
        mi = mujoco_model(model, dt)
        mi.body_mass[-1] += 0.05 * i
        models.append(mi)

    def payloads():
        rollout.rollout(models, d, starts, np.zeros((arms, steps, m.nu)), nstep=steps)
    rows.append((f'MuJoCo rollout, K = {arms}, {arms} payloads, open loop',
                 _best(payloads, repeats) / (steps * arms)))
    state = np.empty((arms, 1, start.size))

    def closed_loop():
        x = starts.copy()
        for _ in range(steps):
            rollout.rollout(m, d, x, zero, nstep=1, state=state)
            x = state[:, 0, :]
    rows.append((f'MuJoCo rollout, K = {arms}, closed loop (one step a call)',
                 _best(closed_loop, repeats) / (steps * arms)))
    datas = [mujoco.MjData(m) for _ in range(arms)]

    def loop():
        for data in datas:
            data.qpos[:], data.qvel[:], data.ctrl[:] = q0, dq0, 0.0
        for _ in range(steps):
            for data in datas:
                mujoco.mj_step(m, data)
    rows.append((f'MuJoCo mj_step, K = {arms} arms in a Python loop',
                 _best(loop, repeats) / (steps * arms)))
    return rows, (f'MuJoCo {mujoco.__version__}: max |ddq - ABA| = {worst:.2g} rad/s^2 over '
                  '20 states (the same arm)')


def main(argv=None):
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--robot', default='panda')
    parser.add_argument('--steps', type=int, default=200)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args(argv)
    rows = measure(args.robot, args.steps, args.repeats)
    from .urdf_model import UrdfModel
    extra, note = mujoco_rows(UrdfModel.load(args.robot), args.steps, args.repeats)
    rows += [(name, tuple(seconds * 1e6)) for name, seconds in extra]
    print(note)
    print(f'{args.robot}: microseconds per arm-step, wall and CPU (load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)')
    for name, (wall, cpu) in rows:
        print(f'  {name:56s} wall {wall:8.2f} us  CPU {cpu:8.2f} us  '
              f'{1e6 / cpu:8.0f} arm-steps/s of CPU')


if __name__ == '__main__':
    main()
