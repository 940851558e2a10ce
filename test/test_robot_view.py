"""
The 3D view's core (``nnftsmc_ros.arm.kinematics``): transforms, the ghost URDF, assets.

The transforms are checked against the URDF itself, independently of the models' forward
kinematics: for every joint, origin (xyz, rpy) times the rotation about (or translation along)
its axis by q, as the URDF specification defines them; and, composed from the root, against
the models' link poses.
"""

import json
import math
import os
import xml.etree.ElementTree as ET

from nnftsmc_ros.arm.kinematics import (AssetResolver, GHOST_PREFIX, GHOST_RGBA, joint_vector,
                                        load_view, quaternion_from_matrix)
from nnftsmc_ros.files import FileRefused
from nnftsmc_ros.ros.foxglove_channels import (GHOST_DESCRIPTION_TOPIC, parse_settings,
                                               ROBOT_DESCRIPTION_TOPIC, three_d_panel)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROBOTS = ('paper_arm', 'ur5', 'panda', 'kinova')


def _rpy(roll, pitch, yaw):
    """Return the URDF's rotation of rpy: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _matrix(quat):
    x, y, z, w = quat
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _urdf_joint(element, q_of):
    """Return (R, p) of a URDF joint element at its position (URDF specification)."""
    origin = element.find('origin')
    xyz = [float(v) for v in (origin.get('xyz', '0 0 0') if origin is not None
                              else '0 0 0').split()]
    rpy = [float(v) for v in (origin.get('rpy', '0 0 0') if origin is not None
                              else '0 0 0').split()]
    rot, pos = _rpy(*rpy), np.array(xyz)
    kind = element.get('type')
    axis_el = element.find('axis')
    axis = [float(v) for v in (axis_el.get('xyz') if axis_el is not None else '1 0 0').split()]
    value = q_of.get(element.get('name'), 0.0)
    if kind in ('revolute', 'continuous'):
        rot = rot @ _axis_angle(axis, value)
    elif kind == 'prismatic':
        pos = pos + rot @ (value * np.asarray(axis) / np.linalg.norm(axis))
    return rot, pos


def _compose(root, transforms):
    """Return {link: (R, p)} in the root frame, composing the transforms from the root."""
    world, todo = {root: (np.eye(3), np.zeros(3))}, list(transforms)
    while todo:
        ready = [t for t in todo if t.parent in world]
        assert ready, f'not a tree from {root}: {todo[:3]}'
        for t in ready:
            r_p, p_p = world[t.parent]
            world[t.child] = (r_p @ _matrix(t.rotation), p_p + r_p @ np.array(t.translation))
            todo.remove(t)
    return world


@pytest.mark.parametrize('robot', ROBOTS)
def test_transforms_are_the_urdf_joints_at_q(robot):
    view = load_view(robot)
    root = ET.fromstring(view.description)
    elements = {j.get('name'): j for j in root.findall('joint')}
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(-1.2, 1.2, view.model.n)
        lo, hi = view.model.position_lower, view.model.position_upper
        q = np.clip(q, lo, hi)
        q_of = dict(zip(view.joint_names, q))
        transforms = view.transforms(q)
        assert len(transforms) == len(elements)  # every joint, fixed ones too
        for t, joint in zip(transforms, view.joints):
            rot, pos = _urdf_joint(elements[joint.name], q_of)
            assert (t.parent, t.child) == (joint.parent, joint.child)
            assert np.allclose(t.translation, pos, atol=1e-9), (robot, joint)
            assert np.allclose(_matrix(t.rotation), rot, atol=1e-9), (robot, joint)
            assert abs(np.linalg.norm(t.rotation) - 1.0) < 1e-12 and t.rotation[3] >= 0.0
        world = _compose(view.root_link, transforms)
        for link, (rot, pos) in view.model.link_poses(q).items():
            assert np.allclose(world[link][0], rot, atol=1e-9)
            assert np.allclose(world[link][1], pos, atol=1e-9)


def test_the_paper_arm_tip_is_at_its_lengths():
    view = load_view('paper_arm')
    q1, q2 = 0.3, 0.9
    world = _compose('world', view.transforms([q1, q2]))
    # base_link's x-y plane is upright (world x-z): link2's frame at l1 = 1 m along link 1
    assert np.allclose(world['link2'][1], (math.cos(q1), 0.0, math.sin(q1)))
    tip = world['link2'][0] @ np.array([1.0, 0.0, 0.0]) + world['link2'][1]  # lce = 1 m
    assert np.allclose(tip, (math.cos(q1) + math.cos(q1 + q2), 0.0,
                             math.sin(q1) + math.sin(q1 + q2)))


def test_quaternions_of_random_rotations():
    rng = np.random.default_rng(1)
    for _ in range(200):
        axis, angle = rng.normal(size=3), rng.uniform(-math.pi, math.pi)
        rot = _axis_angle(axis, angle)
        quat = quaternion_from_matrix(rot)
        assert np.allclose(_matrix(quat), rot, atol=1e-12)
    assert quaternion_from_matrix(np.diag([1.0, -1.0, -1.0])) == (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('robot', ('paper_arm', 'ur5', 'panda'))
def test_ghost_urdf_is_prefixed_translucent_and_loads(robot):
    import pinocchio
    view = load_view(robot)
    ghost = ET.fromstring(view.ghost_description)
    links = [link.get('name') for link in ET.fromstring(view.description).findall('link')]
    assert [link.get('name') for link in ghost.findall('link')] == [GHOST_PREFIX + n
                                                                    for n in links]
    rgba = ' '.join(f'{v:g}' for v in GHOST_RGBA)
    visuals = [v for link in ghost.findall('link') for v in link.findall('visual')]
    assert visuals
    for visual in visuals:
        assert visual.find('material/color').get('rgba') == rgba
        assert not any(m.get('filename', '').endswith('.dae') for m in visual.iter('mesh'))
    # a URDF pinocchio reads: the same joints, the same kinematic tree under ref/
    model = pinocchio.buildModelFromXML(view.ghost_description)
    assert model.nq >= view.model.n
    q = np.zeros(view.model.n)
    ghost_tf = view.ghost_transforms(q)
    assert ghost_tf[0].parent == view.root_link
    assert ghost_tf[0].child == GHOST_PREFIX + view.root_link
    assert [(t.translation, t.rotation) for t in ghost_tf[1:]] == [
        (t.translation, t.rotation) for t in view.transforms(q)]


def test_joint_states_matched_by_name():
    names = ['j3', 'x', 'j1', 'j2']
    assert joint_vector(names, [3.0, 9.0, 1.0, 2.0], ('j1', 'j2', 'j3')).tolist() == [1, 2, 3]
    with pytest.raises(ValueError, match=r"joints \['j3'\] missing"):
        joint_vector(['j1', 'j2'], [1.0, 2.0], ('j1', 'j2', 'j3'))
    with pytest.raises(ValueError, match='non-finite'):
        joint_vector(['j1'], [float('nan')], ('j1',))
    with pytest.raises(ValueError, match='2 names but 1 positions'):
        joint_vector(['j1', 'j2'], [1.0], ('j1',))


def test_assets_served_from_the_share_folder_only(tmp_path):
    share = tmp_path / 'share'
    meshes = share / 'example-robot-data' / 'robots' / 'arm' / 'meshes'
    meshes.mkdir(parents=True)
    (meshes / 'a.stl').write_bytes(b'solid a\nendsolid a\n')
    (tmp_path / 'secret.txt').write_text('secret')
    os.symlink(tmp_path / 'secret.txt', meshes / 'link.stl')
    os.mkfifo(meshes / 'fifo.stl')
    (meshes / 'big.stl').write_bytes(b'x' * 2000)
    resolver = AssetResolver(str(share), max_bytes=1000)
    head = 'package://example-robot-data/robots/arm/meshes/'
    assert resolver.fetch(head + 'a.stl') == b'solid a\nendsolid a\n'
    for uri, reason in ((head + 'link.stl', 'leaves the folder'),
                        (head + '../../../../secret.txt', 'leaves the folder'),
                        (head + 'fifo.stl', 'a FIFO'), (head + 'big.stl', 'more than the 1000'),
                        (head + 'missing.stl', 'No such file'),
                        (head, 'a directory'),
                        ('package://example-robot-data//etc/passwd', 'not a file below'),
                        ('file://' + str(meshes / 'a.stl'), 'only package://'),
                        ('package://other/a.stl', 'only package://'), (None, 'only package://')):
        with pytest.raises(FileRefused, match=reason):
            resolver.fetch(uri)


def test_view_parameters_checked():
    settings = parse_settings({'robot': ' ur5 ', 'tf_rate': 20})
    assert (settings.robot, settings.tf_rate, settings.reference_ghost) == ('ur5', 20.0, True)
    for bad, match in (({'tf_rate': 0}, 'tf_rate'), ({'tf_rate': 5000.0}, 'tf_rate'),
                       ({'robot': 3}, 'robot'), ({'reference_ghost': 'yes'}, 'reference_ghost')):
        with pytest.raises(ValueError, match=match):
            parse_settings(bad)


def test_layout_3d_panel_keys_are_the_sdk_model():
    from foxglove import layouts
    config = three_d_panel()
    assert set(config) - {'title'} <= set(layouts.ThreeDeeConfig()._to_dict())
    topic = config['topics'][ROBOT_DESCRIPTION_TOPIC]
    assert set(topic) <= set(layouts.BaseRendererUrdfTopicSettings()._to_dict())
    (layer,) = config['layers'].values()
    assert set(layer) <= set(layouts.BaseRendererUrdfLayerSettings()._to_dict())
    assert layer['sourceType'] == 'topic' and layer['topic'] == GHOST_DESCRIPTION_TOPIC
    assert layer['layerId'] == 'foxglove.Urdf' and 0 < layer['opacity'] < 1
    json.dumps(config)


def test_bringup_starts_the_bridge_with_the_scenarios_robot(capsys):
    from nnftsmc_ros.package_files import find_shipped_file
    from nnftsmc_ros.tools import bringup
    ur5 = find_shipped_file('config', 'scenarios', 'ur5_default.yaml')
    for argv, robot in (([], 'paper_arm'), (['--scenario', ur5], 'ur5')):
        assert bringup.main(['--dry-run', '--no-trainer', '--foxglove'] + argv) == 0
        line = [x for x in capsys.readouterr().out.splitlines()
                if x.startswith('foxglove_bridge:')]
        assert line and f'-p robot:={robot}' in line[0], line
