"""
Serial arms from their URDF: the pinocchio implementation of :class:`.robot_model.RobotModel`.

A model is loaded by the name of an ``example-robot-data`` robot (:data:`ROBOTS`: ``ur5``, six
joints; ``panda``, its seven arm joints, the two finger joints locked at 0 with pinocchio's
``buildReducedModel``; ``kinova``, a Jaco 2 of six joints, three of them continuous) or from
the path of any URDF of a fixed-base serial arm.  Dynamics are pinocchio's (never written by
hand here): M(q) from CRBA, C(q, dq) dq + G(q) from the non-linear effects, G(q) from
``computeGeneralizedGravity``, forward dynamics from ABA, inverse dynamics from RNEA, link
poses from ``forwardKinematics``.  ``pin.aba`` ignores the URDF's ``<dynamics damping
friction>``: they are read into :attr:`UrdfModel.damping` and :attr:`UrdfModel.friction` for
the plant (:mod:`.robot_plant`) to apply.  Continuous joints are kept as angles (pinocchio's
(cos, sin) pair is built by :meth:`UrdfModel.pin_q`).

Refused, with a one-line :class:`~.robot_model.RobotModelError`: a file that is missing or not
XML, a URDF that urdfdom cannot parse (e.g. a revolute joint without ``<limit>``), a floating
base (a ``floating`` joint or a free-flyer root), a joint type the laws cannot handle
(planar, spherical, ...; revolute, continuous and prismatic joints are accepted), a tree that
is not one serial chain, no movable joint, an effort or velocity limit <= 0, a negative or
non-finite mass, an indefinite inertia, M(q) not positive definite at mid-range (a massless
tip, a zero axis), and, when ``require_meshes`` (the 3D view), a mesh file that does not exist.
Units: rad, rad/s, N m, kg, m, kg m^2.
"""

import math
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

from .robot_model import per_joint, RobotModel, RobotModelError

#: example-robot-data robots known by name: URDF path under ``robots/`` and the joints locked.
ROBOTS = {
    'ur5': ('ur_description/urdf/ur5_robot.urdf', ()),
    'panda': ('panda_description/urdf/panda.urdf', ('panda_finger_joint1',
                                                    'panda_finger_joint2')),
    'kinova': ('kinova_description/robots/kinova.urdf', ()),
}

#: States (q, dq) whose M and bias :meth:`UrdfModel.mass_and_bias` remembers: this tick's
#: and the last one's.
TERMS_KEPT = 2

#: pinocchio joint models of one degree of freedom that the laws handle (nq = nv = 1).
SUPPORTED_JOINTS = ('JointModelRX', 'JointModelRY', 'JointModelRZ',
                    'JointModelRevoluteUnaligned', 'JointModelPX', 'JointModelPY',
                    'JointModelPZ', 'JointModelPrismaticUnaligned')
#: Continuous (unbounded revolute) joints: pinocchio keeps (cos, sin) of the angle (nq = 2,
#: nv = 1); the interface takes the angle and converts (:meth:`UrdfModel.pin_q`).
UNBOUNDED_JOINTS = ('JointModelRUBX', 'JointModelRUBY', 'JointModelRUBZ',
                    'JointModelRevoluteUnboundedUnaligned')


def _pin():
    import pinocchio
    return pinocchio


def example_robot_data_share():
    """
    Return the ``share`` folder holding ``example-robot-data/robots`` (the wheel's cmeel prefix).

    Looked up on ``sys.path`` and under ``sys.prefix``; raises RobotModelError if absent.
    """
    candidates = [os.path.join(p, 'cmeel.prefix', 'share') for p in sys.path if p]
    candidates.append(os.path.join(sys.prefix, 'share'))
    for share in candidates:
        if os.path.isdir(os.path.join(share, 'example-robot-data', 'robots')):
            return share
    raise RobotModelError('example-robot-data not found (pip package example-robot-data)')


def robot_urdf_path(name):
    """Return (URDF path, joints to lock) of the example-robot-data robot ``name``."""
    if name not in ROBOTS:
        raise RobotModelError(f'unknown robot {name!r}: known are {sorted(ROBOTS)} '
                              'or give a URDF path')
    rel, locked = ROBOTS[name]
    return os.path.join(example_robot_data_share(), 'example-robot-data', 'robots', rel), locked


def _check_xml(path):
    """Parse the URDF as XML and check what urdfdom would only report on stderr."""
    if not os.path.isfile(path):
        raise RobotModelError(f'{path}: URDF file not found')
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotModelError(f'{path}: not an XML file: {exc}') from None
    if root.tag != 'robot':
        raise RobotModelError(f'{path}: not a URDF (root element <{root.tag}>, not <robot>)')
    for joint in root.iter('joint'):
        jtype, jname = joint.get('type'), joint.get('name')
        if jtype == 'floating':
            raise RobotModelError(f'{path}: floating base (joint {jname} is floating); '
                                  'only fixed-base arms are supported')
        if jtype in ('revolute', 'prismatic') and joint.find('limit') is None:
            raise RobotModelError(f'{path}: {jtype} joint {jname} has no <limit>')
    return root


def _mesh_paths(root, path, package_dirs):
    """Yield (link name, mesh filename, resolved path) of every mesh of the URDF."""
    base = os.path.dirname(os.path.abspath(path))
    for link in root.iter('link'):
        for mesh in link.iter('mesh'):
            name = mesh.get('filename', '')
            if name.startswith('package://'):
                rel = name[len('package://'):]
                found = [os.path.join(d, rel) for d in package_dirs]
                resolved = next((f for f in found if os.path.isfile(f)),
                                found[0] if found else rel)
            elif name.startswith('file://'):
                resolved = name[len('file://'):]
            else:
                resolved = os.path.join(base, name)
            yield link.get('name'), name, resolved


def _check_inertias(model, where, joint_names, q):
    """Refuse a negative or non-finite mass, an indefinite inertia or a singular M(q)."""
    for j, name in enumerate(joint_names, start=1):
        body = model.inertias[j]
        inertia = np.array(body.inertia)
        if not (math.isfinite(body.mass) and body.mass >= 0.0
                and np.all(np.isfinite(inertia)) and np.all(np.isfinite(body.lever))):
            raise RobotModelError(f'{where}: the links moved by joint {name} have mass '
                                  f'{body.mass:g} (must be finite and >= 0)')
        if np.linalg.eigvalsh(0.5 * (inertia + inertia.T)).min() < -1e-12:
            raise RobotModelError(f'{where}: the links moved by joint {name} have an inertia '
                                  'that is not positive semi-definite')
    data = model.createData()
    mass = _pin().crba(model, data, q)
    if not np.all(np.isfinite(mass)) or np.linalg.eigvalsh(mass).min() <= 0.0:
        raise RobotModelError(f'{where}: M(q) is not positive definite at mid-range (a link '
                              'without mass or inertia, or a zero joint axis)')


class UrdfModel(RobotModel):
    """
    A fixed-base serial arm's rigid-body model from pinocchio (nominal bias = C0 dq + G0).

    Build with :meth:`load` (a name of :data:`ROBOTS` or a URDF path).  ``model`` is the
    pinocchio model (owned: :meth:`perturbed` works on a copy).  ``damping`` (N m s/rad) and
    ``friction`` (N m) are the URDF's ``<dynamics>`` per joint.
    """

    bias_includes_gravity = True

    def __init__(self, model, name=None, urdf_path=None, package_dirs=()):
        """Wrap a pinocchio model of a serial arm (checked: joint types, chain, limits)."""
        pin = self.pin = _pin()
        self.model = model
        self.data = model.createData()
        self.name = name or model.name
        self.urdf_path = urdf_path
        self.package_dirs = tuple(package_dirs)
        where = urdf_path or self.name
        if model.njoints < 2:
            raise RobotModelError(f'{where}: no movable joint')
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = jm.shortname()
            jname = model.names[j]
            if kind == 'JointModelFreeFlyer':
                raise RobotModelError(f'{where}: floating base (joint {jname} is a free flyer)')
            if kind not in SUPPORTED_JOINTS + UNBOUNDED_JOINTS:
                raise RobotModelError(f'{where}: joint {jname} is {kind} (nq {jm.nq}, nv '
                                      f'{jm.nv}): only revolute, continuous and prismatic '
                                      'joints are supported')
            if model.parents[j] != j - 1:
                raise RobotModelError(f'{where}: not a serial chain: joint {jname} hangs on '
                                      f'{model.names[model.parents[j]]}, not on '
                                      f'{model.names[j - 1]}')
        self.n = model.nv
        self.joint_names = tuple(model.names[1:])
        kinds = [model.joints[j].shortname() for j in range(1, model.njoints)]
        idx_q = np.array([model.joints[j].idx_q for j in range(1, model.njoints)])
        unbounded = np.array([k in UNBOUNDED_JOINTS for k in kinds])
        self.continuous = tuple(np.flatnonzero(unbounded).tolist())
        self._plain = (idx_q[~unbounded], np.flatnonzero(~unbounded))
        self._unbounded = (idx_q[unbounded], np.flatnonzero(unbounded))
        lower = np.array(model.lowerPositionLimit, dtype=float)[idx_q]
        upper = np.array(model.upperPositionLimit, dtype=float)[idx_q]
        self.position_lower = np.where(unbounded, -np.inf, lower)
        self.position_upper = np.where(unbounded, np.inf, upper)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        self.effort_limit = np.array(model.effortLimit, dtype=float)
        for field, values in (('effort', self.effort_limit),
                              ('velocity', self.velocity_limit)):
            for jn, v in zip(self.joint_names, values):
                if not v > 0.0:
                    raise RobotModelError(f'{where}: joint {jn} has {field} limit {v:g} '
                                          '(must be > 0)')
        _check_inertias(model, where, self.joint_names, self.pin_q(self.neutral()))
        self.damping = np.array(model.damping, dtype=float)
        self.friction = np.array(model.friction, dtype=float)
        self.link_names = tuple(f.name for f in model.frames
                                if f.type == pin.FrameType.BODY)
        self._body_frames = tuple(model.getFrameId(n) for n in self.link_names)
        self.last_joint = model.njoints - 1
        self._terms = {}
        self._fresh_arrays = None  # whether crba / nonLinearEffects return arrays of their own

    @classmethod
    def load(cls, robot, require_meshes=False):
        """
        Load ``robot``: a name of :data:`ROBOTS` or the path of a URDF file.

        ``require_meshes``: refuse a URDF whose mesh files are missing (the 3D view needs them;
        dynamics do not).
        """
        pin = _pin()
        if robot in ROBOTS or (isinstance(robot, str) and os.sep not in robot
                               and not robot.endswith('.urdf') and not os.path.exists(robot)):
            path, locked = robot_urdf_path(robot)  # unknown names refused there
            name = robot
        else:
            path, locked, name = os.fspath(robot), (), None
        try:
            package_dirs = (example_robot_data_share(),)
        except RobotModelError:
            package_dirs = ()
        root = _check_xml(path)
        try:
            model = pin.buildModelFromUrdf(path)
        except (ValueError, RuntimeError) as exc:
            raise RobotModelError(f'{path}: URDF does not parse: {exc}') from None
        if locked:
            ids = [model.getJointId(j) for j in locked]
            model = pin.buildReducedModel(model, ids, pin.neutral(model))
        out = cls(model, name, path, package_dirs)
        if require_meshes:
            out.check_meshes(root)
        return out

    def check_meshes(self, root=None):
        """Raise RobotModelError naming the first mesh file that does not exist."""
        if self.urdf_path is None:
            return
        root = root if root is not None else _check_xml(self.urdf_path)
        for link, name, resolved in _mesh_paths(root, self.urdf_path, self.package_dirs):
            if not os.path.isfile(resolved):
                raise RobotModelError(f'{self.urdf_path}: mesh {name} of link {link} not found')

    def mesh_files(self):
        """Return [(link, URDF filename, resolved path)] of every mesh (for the 3D view)."""
        if self.urdf_path is None:
            return []
        return list(_mesh_paths(_check_xml(self.urdf_path), self.urdf_path,
                                self.package_dirs))

    def perturbed(self, payload_mass=0.0, payload_com=(0.0, 0.0, 0.0),
                  payload_inertia=(0.0, 0.0, 0.0), inertia_error=0.0):
        """
        Return a copy with a payload on the last link and the link inertias scaled.

        The payload (mass kg, centre of mass m and rotational inertia about it kg m^2, as
        (Ixx, Iyy, Izz) or 3x3, all in the last joint's frame) is added to the last link's
        spatial inertia (``model.inertias[n] + pin.Inertia(...)``).  ``inertia_error`` (one
        number or one per link, > -1) scales each link's mass and rotational inertia by
        (1 + e), its centre of mass unchanged, before the payload is added.
        """
        pin = _pin()
        err = per_joint(inertia_error, self.n, 'inertia_error')
        if np.any(err <= -1.0):
            raise RobotModelError(f'inertia_error: every entry must be > -1, got {err.tolist()}')
        mass = float(payload_mass)
        if not (math.isfinite(mass) and mass >= 0.0):
            raise RobotModelError(f'payload mass must be finite and >= 0, got {payload_mass!r}')
        com = np.asarray(payload_com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise RobotModelError(f'payload com: expected 3 finite numbers, got {payload_com!r}')
        inertia = np.asarray(payload_inertia, dtype=float)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise RobotModelError('payload inertia: expected 3 numbers (Ixx Iyy Izz) or 3x3, '
                                  f'got {payload_inertia!r}')
        if not np.allclose(inertia, inertia.T) or np.linalg.eigvalsh(inertia).min() < 0.0:
            raise RobotModelError('payload inertia: must be symmetric positive semi-definite')
        model = self.model.copy()
        for j in range(1, model.njoints):
            y = model.inertias[j]
            model.inertias[j] = pin.Inertia((1.0 + err[j - 1]) * y.mass, y.lever.copy(),
                                            (1.0 + err[j - 1]) * y.inertia)
        if mass > 0.0:
            model.inertias[self.last_joint] = (model.inertias[self.last_joint]
                                               + pin.Inertia(mass, com, inertia))
        out = UrdfModel(model, self.name, self.urdf_path, self.package_dirs)
        out.damping, out.friction = self.damping.copy(), self.friction.copy()
        return out

    def _q(self, q):
        return np.asarray(q, dtype=float)

    def pin_q(self, q):
        """
        Return pinocchio's configuration (nq) for joint angles q (n, or (K, n) for K arms).

        The identity without continuous joints; a continuous joint's angle becomes its
        (cos, sin) pair.
        """
        q = np.asarray(q, dtype=float)
        if not self.continuous:
            return q
        out = np.empty(q.shape[:-1] + (self.model.nq,))
        (plain_q, plain_v), (cont_q, cont_v) = self._plain, self._unbounded
        out[..., plain_q] = q[..., plain_v]
        angle = q[..., cont_v]
        out[..., cont_q] = np.cos(angle)
        out[..., cont_q + 1] = np.sin(angle)
        return out

    def mass_matrix(self, q):
        """Return M(q) from CRBA (symmetric, both triangles), kg m^2."""
        return self.pin.crba(self.model, self.data, self.pin_q(q)).copy()

    def coriolis(self, q, dq):
        """Return C(q, dq) dq = nle - G, N m."""
        pin = self.pin
        q, dq = self.pin_q(q), self._q(dq)
        return (pin.nonLinearEffects(self.model, self.data, q, dq).copy()
                - pin.computeGeneralizedGravity(self.model, self.data, q))

    def mass_and_bias(self, q, dq):
        """
        Return (M(q) from CRBA, C dq + G from the non-linear effects), read-only arrays.

        The values of :meth:`mass_matrix` and :meth:`bias`, remembered for the last
        :data:`TERMS_KEPT` states (q, dq), keyed by their exact floats: a law's coupling at
        tick k and the time-delay estimate at tick k + 1 (which needs the terms of tick k's
        state) then share one CRBA and one non-linear-effects call per tick (doc/speed.md).
        """
        return self.state_terms(np.array((*q, *dq), dtype=np.float64))

    def state_terms(self, state):
        """
        Return :meth:`mass_and_bias` of one state array (2 n,): q (rad) then dq (rad/s).

        The compiled tick's form (``control.kernels``): the state's bytes are the key, the
        array's halves go to pinocchio without a conversion.
        """
        state = np.asarray(state, dtype=np.float64)
        key = state.tobytes()
        terms = self._terms.get(key)
        if terms is None:
            terms = self._terms[key] = self.fresh_terms(state)
            if len(self._terms) > TERMS_KEPT:
                del self._terms[next(iter(self._terms))]
        return terms

    def fresh_terms(self, state):
        """
        Return (M from CRBA, bias from the non-linear effects) of a state array, not remembered.

        The values of :meth:`state_terms` (read-only arrays) for a caller that keeps them
        itself (DDPG-NNFTSMC's compiled tick hands them to its compensator for the next tick).
        """
        n = self.n
        return self.terms_of(state[:n], state[n:])

    def terms_of(self, q, dq):
        """
        Return :meth:`fresh_terms` of q (rad) and dq (rad/s), two float64 arrays (n,).

        For a caller with views of its state's halves kept from tick to tick (DDPG-NNFTSMC's
        compiled tick: no slicing per tick, doc/speed.md "Sixth pass").
        """
        pin, model, data = self.pin, self.model, self.data
        qp = self.pin_q(q) if self.continuous else q
        mass = pin.crba(model, data, qp)
        bias = pin.nonLinearEffects(model, data, qp, dq)
        if self._fresh_arrays is None:  # does pinocchio hand out new arrays? (once)
            self._fresh_arrays = bool(mass.flags.owndata and bias.flags.owndata)
        if not self._fresh_arrays:  # views of pinocchio's storage: copies
            mass, bias = mass.copy(), bias.copy()
        mass.setflags(write=False)  # cheaper than flags.writeable (doc/speed.md)
        bias.setflags(write=False)
        return mass, bias

    def gravity(self, q):
        """Return G(q), N m."""
        return self.pin.computeGeneralizedGravity(self.model, self.data, self.pin_q(q)).copy()

    def bias(self, q, dq):
        """Return C(q, dq) dq + G(q) (pinocchio's non-linear effects), N m."""
        return self.pin.nonLinearEffects(self.model, self.data, self.pin_q(q),
                                         self._q(dq)).copy()

    def forward_dynamics(self, q, dq, tau):
        """Return ddq from ABA (rigid body: no friction, no damping), rad/s^2."""
        return self.pin.aba(self.model, self.data, self.pin_q(q), self._q(dq), self._q(tau)).copy()

    def inverse_dynamics(self, q, dq, ddq):
        """Return tau = M ddq + C dq + G from RNEA, N m."""
        return self.pin.rnea(self.model, self.data, self.pin_q(q), self._q(dq),
                             self._q(ddq)).copy()

    def computed_torque(self, q, dq, v):
        """Return M v + C dq + G in one RNEA call (the bias includes gravity), N m."""
        return self.inverse_dynamics(q, dq, v)

    def energy(self, q, dq):
        """Return kinetic plus potential energy, J (pinocchio's, for the conservation test)."""
        pin = self.pin
        q, dq = self.pin_q(q), self._q(dq)
        return (pin.computeKineticEnergy(self.model, self.data, q, dq)
                + pin.computePotentialEnergy(self.model, self.data, q))

    def link_poses(self, q):
        """Return {link: (R 3x3, p 3)} of every URDF link (body frame) in the base frame, m."""
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, self.pin_q(q))
        out = {}
        for name, fid in zip(self.link_names, self._body_frames):
            pose = self.data.oMf[fid]
            out[name] = (pose.rotation.copy(), pose.translation.copy())
        return out

    def neutral(self):
        """Return a configuration inside the limits: the middle of each finite range, rad."""
        lo, hi = self.position_lower, self.position_upper
        finite = np.isfinite(lo) & np.isfinite(hi)
        return 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0))


def main(argv=None):
    """
    Print a robot's joints and limits, or its one-line refusal (exit status 1).

    ``python -m nnftsmc_ros.arm.urdf_model ROBOT [--meshes]``: ROBOT is a name of
    :data:`ROBOTS` or a URDF path; ``--meshes`` also checks that every mesh file exists.
    """
    import argparse
    parser = argparse.ArgumentParser(description=main.__doc__.strip().split('\n')[0])
    parser.add_argument('robot', help=f'one of {sorted(ROBOTS)} or a URDF path')
    parser.add_argument('--meshes', action='store_true', help='require the mesh files')
    args = parser.parse_args(argv)
    try:
        model = UrdfModel.load(args.robot, require_meshes=args.meshes)
    except RobotModelError as exc:
        print(f'refused: {exc}', file=sys.stderr)
        return 1
    print(f'{model.name}: {model.n} joints ({model.urdf_path})')
    print(f'  {"joint":28s} {"lower rad":>10s} {"upper rad":>10s} {"rad/s":>7s} {"N m":>7s} '
          f'{"damping":>8s} {"friction":>8s}')
    for j, name in enumerate(model.joint_names):
        kind = ' (continuous)' if j in model.continuous else ''
        print(f'  {name:28s} {model.position_lower[j]:10.4g} {model.position_upper[j]:10.4g} '
              f'{model.velocity_limit[j]:7.4g} {model.effort_limit[j]:7.4g} '
              f'{model.damping[j]:8.4g} {model.friction[j]:8.4g}{kind}')
    q = model.neutral()
    print(f'  mass {sum(y.mass for y in model.model.inertias):.4g} kg, gravity torque at '
          f'mid-range {[round(float(g), 3) for g in model.gravity(q)]} N m')
    return 0


if __name__ == '__main__':
    sys.exit(main())
