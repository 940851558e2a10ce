"""
The arm in 3D (issue 23 §3): its URDF, one transform per URDF joint, the reference ghost, meshes.

No rclpy, no Foxglove SDK: the Foxglove bridge (``nodes/foxglove_bridge.py``) only translates.

- :func:`load_view` builds a :class:`RobotView` for ``paper_arm`` (the closed-form
  :class:`~.robot_model.PaperArmModel` and the shipped ``config/robots/paper_arm.urdf``) or a
  URDF arm (:class:`~.urdf_model.UrdfModel`: ``ur5``, ``panda``, ``kinova`` or a URDF path;
  its meshes must exist).
- :meth:`RobotView.transforms` is forward kinematics through the one
  :meth:`~.robot_model.RobotModel.link_poses` interface (pinocchio's ``framesForwardKinematics``
  for URDF arms): for every URDF joint, fixed ones too, the pose of the child link in the
  parent link, ``T_parent^-1 T_child`` (translation m, rotation as a unit quaternion x, y, z,
  w).  Frame names are the URDF link names, the way robot_state_publisher publishes ``/tf``.
- :meth:`RobotView.ghost_transforms` is the same tree under the prefix :data:`GHOST_PREFIX`
  (``ref/``) for the reference pose q_d, hung on the real root link by an identity transform;
  :attr:`RobotView.ghost_description` is the URDF with every link renamed ``ref/<link>`` and
  every visual translucent (:data:`GHOST_RGBA`; a Collada visual, whose embedded materials
  Foxglove would use instead, is replaced by the link's collision geometry).
- :func:`joint_vector` matches a JointState's names to the model's joints (by name, any order,
  extra names ignored; a missing joint or a non-finite value is refused).
- :class:`AssetResolver` maps ``package://example-robot-data/...`` URIs to the installed
  ``share/example-robot-data`` folder and reads the file: anything else, a path leaving that
  folder (``..``, a link out), a non-regular file or one above :data:`MAX_ASSET_BYTES` is
  refused.
"""

import math
import os
from typing import List, NamedTuple, Sequence, Tuple
import xml.etree.ElementTree as ET

import numpy as np

from .robot_model import RobotModelError
from ..files import FileRefused, read_regular
from ..package_files import find_shipped_file

#: Frame prefix of the reference ghost's links.
GHOST_PREFIX = 'ref/'
#: The ghost's colour, r g b a (a < 1: translucent).
GHOST_RGBA = (0.25, 0.6, 1.0, 0.35)
#: The package name of example-robot-data's ``package://`` URIs.
ASSET_PACKAGE = 'example-robot-data'
#: Largest asset file served, bytes (the largest example-robot-data mesh is a few MB).
MAX_ASSET_BYTES = 64 * 1024 * 1024


class Transform(NamedTuple):
    """A parent -> child transform: translation (x, y, z) m, rotation (x, y, z, w)."""

    parent: str
    child: str
    translation: Tuple[float, float, float]
    rotation: Tuple[float, float, float, float]


class UrdfJoint(NamedTuple):
    """A URDF joint of the tree: its name, parent link and child link."""

    name: str
    parent: str
    child: str


def quaternion_from_matrix(rot) -> Tuple[float, float, float, float]:
    """Return the unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    m = np.asarray(rot, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    if q[3] < 0.0:
        q = -q
    return tuple(float(v) for v in q)


def urdf_tree(root: ET.Element) -> Tuple[str, List[UrdfJoint]]:
    """Return (root link, joints in document order) of a parsed URDF; RobotModelError if none."""
    joints = [UrdfJoint(j.get('name'), j.find('parent').get('link'), j.find('child').get('link'))
              for j in root.findall('joint')]
    children = {j.child for j in joints}
    roots = [link.get('name') for link in root.findall('link')
             if link.get('name') not in children]
    if len(roots) != 1:
        raise RobotModelError(f'URDF {root.get("name")!r}: expected one root link, got '
                              f'{roots}')
    return roots[0], joints


def ghost_urdf(root: ET.Element, prefix: str = GHOST_PREFIX, rgba=GHOST_RGBA) -> str:
    """
    Return the URDF text of the reference ghost: links ``prefix + name``, visuals translucent.

    Every visual gets the material ``ghost`` (colour ``rgba``).  A link whose visuals use a
    Collada (``.dae``) mesh gets its collision elements as visuals instead (Foxglove draws a
    Collada mesh with its embedded materials and would ignore the colour).
    """
    ghost = ET.fromstring(ET.tostring(root))
    ghost.set('name', prefix + (root.get('name') or 'robot'))
    for material in ghost.findall('material'):
        ghost.remove(material)
    colour = ' '.join(f'{v:g}' for v in rgba)
    for link in ghost.findall('link'):
        link.set('name', prefix + link.get('name'))
        visuals = link.findall('visual')
        collada = any(m.get('filename', '').lower().endswith('.dae')
                      for v in visuals for m in v.iter('mesh'))
        collisions = link.findall('collision')
        if collada and collisions:
            for visual in visuals:
                link.remove(visual)
            visuals = []
            for collision in collisions:
                visual = ET.SubElement(link, 'visual')
                visual.extend(list(collision))
                visuals.append(visual)
        for visual in visuals:
            for material in visual.findall('material'):
                visual.remove(material)
            material = ET.SubElement(visual, 'material', name='ghost')
            ET.SubElement(material, 'color', rgba=colour)
    for joint in ghost.findall('joint'):
        for tag in ('parent', 'child'):
            element = joint.find(tag)
            element.set('link', prefix + element.get('link'))
    for gazebo in ghost.findall('gazebo'):
        ghost.remove(gazebo)
    return ET.tostring(ghost, encoding='unicode')


def joint_vector(names: Sequence[str], positions: Sequence[float],
                 joint_names: Sequence[str]) -> np.ndarray:
    """
    Return the positions of ``joint_names`` (rad or m) from a JointState's names / positions.

    Matched by name (any order; names of other joints ignored).  Raises ValueError (one line)
    for a length mismatch, a missing joint or a non-finite position.
    """
    names, positions = list(names), list(positions)
    if len(names) != len(positions):
        raise ValueError(f'{len(names)} names but {len(positions)} positions')
    index = {name: i for i, name in enumerate(names)}
    missing = [j for j in joint_names if j not in index]
    if missing:
        raise ValueError(f'joints {missing} missing (got {names[:8]})')
    q = np.array([float(positions[index[j]]) for j in joint_names])
    if not np.all(np.isfinite(q)):
        raise ValueError(f'non-finite position {q.tolist()}')
    return q


class RobotView:
    """
    What the 3D view needs of one arm: descriptions, the joint tree and the transforms of q.

    ``model``: a :class:`~.robot_model.RobotModel`; ``urdf_path``: its URDF (link names must
    be those of ``model.link_poses``, the root link excepted, which is the base frame).
    """

    def __init__(self, model, urdf_path: str):
        """Read the URDF and check that the model poses every non-root link."""
        self.model = model
        self.urdf_path = urdf_path
        with open(urdf_path, encoding='utf-8') as handle:
            self.description = handle.read()
        root = ET.fromstring(self.description)
        self.root_link, self.joints = urdf_tree(root)
        self.ghost_description = ghost_urdf(root)
        poses = model.link_poses(np.zeros(model.n))
        unposed = [j.child for j in self.joints if j.child not in poses]
        if unposed:
            raise RobotModelError(f'{urdf_path}: the model does not pose links {unposed}')
        self.joint_names = tuple(model.joint_names)
        self.link_names = (self.root_link,) + tuple(j.child for j in self.joints)

    def transforms(self, q, prefix: str = '') -> List[Transform]:
        """Return one :class:`Transform` per URDF joint for positions q (rad / m), in order."""
        poses = self.model.link_poses(np.asarray(q, dtype=float))
        identity = (np.eye(3), np.zeros(3))
        out = []
        for joint in self.joints:
            r_p, p_p = poses.get(joint.parent, identity)  # the root link: the base frame
            r_c, p_c = poses[joint.child]
            rot = r_p.T @ r_c
            trans = r_p.T @ (np.asarray(p_c) - np.asarray(p_p))
            out.append(Transform(prefix + joint.parent, prefix + joint.child,
                                 tuple(float(v) for v in trans), quaternion_from_matrix(rot)))
        return out

    def ghost_transforms(self, q_d) -> List[Transform]:
        """Return the ghost's transforms for q_d: root -> ref/root (identity), then the tree."""
        hang = Transform(self.root_link, GHOST_PREFIX + self.root_link, (0.0, 0.0, 0.0),
                         (0.0, 0.0, 0.0, 1.0))
        return [hang] + self.transforms(q_d, GHOST_PREFIX)


def paper_arm_urdf() -> str:
    """Return the path of the shipped ``config/robots/paper_arm.urdf`` or RobotModelError."""
    path = find_shipped_file('config', 'robots', 'paper_arm.urdf')
    if path is None:
        raise RobotModelError('config/robots/paper_arm.urdf not found (package not installed?)')
    return path


def load_view(robot: str) -> RobotView:
    """Return the :class:`RobotView` of ``paper_arm`` or a URDF arm (name or path)."""
    if robot == 'paper_arm':
        from .robot_model import PaperArmModel
        return RobotView(PaperArmModel(), paper_arm_urdf())
    from .urdf_model import UrdfModel
    model = UrdfModel.load(robot, require_meshes=True)
    return RobotView(model, model.urdf_path)


class AssetResolver:
    """
    Serve ``package://example-robot-data/<path>`` from ``<share>/example-robot-data/<path>``.

    ``share``: the folder holding ``example-robot-data`` (default: the installed one, see
    :func:`~.urdf_model.example_robot_data_share`).  :meth:`fetch` returns the bytes or raises
    :class:`~nnftsmc_ros.files.FileRefused` with the reason.
    """

    def __init__(self, share: str = None, max_bytes: int = MAX_ASSET_BYTES):
        """Serve files of ``share/example-robot-data``, at most ``max_bytes`` each."""
        if share is None:
            from .urdf_model import example_robot_data_share
            share = example_robot_data_share()
        self.root = os.path.join(share, ASSET_PACKAGE)
        self.max_bytes = int(max_bytes)

    def path(self, uri: str) -> str:
        """Return the file a URI names, inside :attr:`root`; FileRefused otherwise."""
        head = f'package://{ASSET_PACKAGE}/'
        if not isinstance(uri, str) or not uri.startswith(head):
            raise FileRefused(f'{uri!r:.120}: only {head}... URIs are served')
        rel = uri[len(head):]
        if not rel or '\x00' in rel or rel.startswith('/'):
            raise FileRefused(f'{uri!r:.120}: not a file below {head}')
        return os.path.join(self.root, *rel.split('/'))

    def fetch(self, uri: str) -> bytes:
        """Return the bytes of the file ``uri`` names (see the class docstring)."""
        try:
            return read_regular(self.path(uri), root=self.root, max_bytes=self.max_bytes)
        except FileRefused:
            raise
        except OSError as err:
            raise FileRefused(f'{uri!r:.120}: {err.strerror or err}') from None
