"""The design as a URDF: loaded by pinocchio it is the kernel's arm (torques along a path
to 1e-9, the tool frame where forward kinematics puts it), and its XML has what a URDF
consumer looks for."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.kinematics import forward_kinematics
from dimopt_ros.core.urdf import arm_urdf, write_urdf
from helpers import random_case, random_material


def model_of(links, material):
    model = pin.buildModelFromXML(arm_urdf(links, material))
    model.gravity.linear = np.array([0.0, 0.0, -material.gravity])
    return model


@pytest.mark.parametrize('seed,gravity,elbow,payload', [
    (0, 0.0, 'up', False), (1, 9.81, 'down', False), (2, 0.0, 'down', True),
    (3, 9.81, 'up', True), (4, 9.81, 'down', True)])
def test_urdf_torques_equal_the_kernel(seed, gravity, elbow, payload):
    rng = np.random.default_rng(700 + seed)
    links, path = random_case(rng, samples=101,
                              profile='trapezoidal' if seed % 2 else 'triangular')
    mat = random_material(rng, gravity, elbow, payload)
    ev = evaluate(path, links, mat)
    model = model_of(links, mat)
    assert model.nq == 3 and [model.names[i] for i in range(1, 4)] == \
        ['joint1', 'joint2', 'joint3']
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q, v, a)
                    for q, v, a in zip(ev.q[0], ev.qd[0], ev.qdd[0])])
    scale = np.abs(ev.tau).max()
    np.testing.assert_allclose(tau, ev.tau[0], rtol=0, atol=1e-9 * scale)
    total = mat.mass_per_length * links.sum() + mat.payload_mass
    assert sum(i.mass for i in model.inertias) == pytest.approx(total, rel=1e-12)


def test_tool_frame_is_forward_kinematics():
    rng = np.random.default_rng(9)
    links = np.array([0.8, 1.1, 0.7])
    model = model_of(links, Material(payload_mass=0.3))
    data = model.createData()
    tool = model.getFrameId('tool')
    for q in rng.uniform(-math.pi, math.pi, (20, 3)):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[tool].translation, forward_kinematics(q, links),
                                   rtol=0, atol=1e-12)
        # x of the tool frame lies along link 3 (elevation theta2 + theta3 in the plane
        # of theta1)
        x = data.oMf[tool].rotation[:, 0]
        e = q[1] + q[2]
        np.testing.assert_allclose(x, [math.cos(e) * math.cos(q[0]),
                                       math.cos(e) * math.sin(q[0]), math.sin(e)],
                                   atol=1e-12)


@pytest.mark.parametrize('payload', [0.0, 0.4])
def test_urdf_xml_structure(payload):
    links = (1.0, 0.9, 0.6)
    mat = Material(mass_per_length=2.0, radius=0.05, payload_mass=payload,
                   payload_inertia=(1e-3, 2e-3, 3e-3) if payload else (0.0, 0.0, 0.0))
    root = ET.fromstring(arm_urdf(links, mat, name='cell_7', effort=(50, 80, 30)))
    assert root.tag == 'robot' and root.get('name') == 'cell_7'
    names = [link.get('name') for link in root.iter('link')]
    expected = ['base_link', 'link1', 'link2', 'link3', 'tool'] + (['payload'] if payload
                                                                   else [])
    assert names == expected
    joints = {j.get('name'): j for j in root.iter('joint')}
    assert set(joints) == {'joint1', 'joint2', 'joint3', 'tool_joint'} | (
        {'payload_joint'} if payload else set())
    for i, (parent, xyz, axis, effort) in enumerate((
            ('base_link', (0, 0, 0), (0, 0, 1), 50), ('link1', (0, 0, 1.0), (0, -1, 0), 80),
            ('link2', (0.9, 0, 0), (0, -1, 0), 30))):
        j = joints[f'joint{i + 1}']
        assert j.get('type') == 'revolute'
        assert j.find('parent').get('link') == parent
        assert j.find('child').get('link') == f'link{i + 1}'
        assert tuple(map(float, j.find('origin').get('xyz').split())) == xyz
        assert tuple(map(float, j.find('axis').get('xyz').split())) == axis
        limit = j.find('limit')
        assert float(limit.get('effort')) == effort
        assert float(limit.get('lower')) <= -math.pi and float(limit.get('upper')) >= math.pi
        assert float(limit.get('velocity')) > 0
    tool = joints['tool_joint']
    assert tool.get('type') == 'fixed' and tool.find('parent').get('link') == 'link3'
    assert tuple(map(float, tool.find('origin').get('xyz').split())) == (0.6, 0, 0)
    for link in root.iter('link'):
        if link.get('name').startswith('link'):
            a = links[int(link.get('name')[-1]) - 1]
            assert float(link.find('inertial/mass').get('value')) == pytest.approx(2.0 * a)
            for kind in ('visual', 'collision'):
                cyl = link.find(f'{kind}/geometry/cylinder')
                assert float(cyl.get('length')) == a and float(cyl.get('radius')) == 0.05
            rpy = tuple(map(float, link.find('visual/origin').get('rpy').split()))
            assert rpy == ((0, 0, 0) if link.get('name') == 'link1' else (0, math.pi / 2, 0))
    if payload:
        inertial = next(li for li in root.iter('link') if li.get('name') == 'payload')
        assert float(inertial.find('inertial/mass').get('value')) == 0.4
        assert float(inertial.find('inertial/inertia').get('izz')) == 3e-3


def test_write_urdf(tmp_path):
    target = tmp_path / 'arm.urdf'
    mat = Material(payload_mass=1.0)
    assert write_urdf(str(target), [1, 1, 0.9], mat) == str(target)
    assert target.read_text() == arm_urdf([1, 1, 0.9], mat)
    assert [p.name for p in tmp_path.iterdir()] == ['arm.urdf']


@pytest.mark.parametrize('kwargs,field', [
    (dict(links=[1, 0, 1]), 'a2'), (dict(links=[1, 1]), 'links'),
    (dict(name='my arm"'), 'name'), (dict(effort=(1, 2)), 'effort'),
    (dict(effort=(1, -2, 3)), 'effort[1]')])
def test_bad_urdf_input_names_the_field(kwargs, field):
    args = dict(links=[1, 1, 1]) | kwargs
    with pytest.raises(InvalidParameterError) as e:
        arm_urdf(args.pop('links'), **args)
    assert e.value.field == field
