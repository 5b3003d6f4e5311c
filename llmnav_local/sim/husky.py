"""The Husky with its six fixed, collision-free links lumped into the base: same rigid body, fewer links.

pybullet_data's `husky/husky.urdf` has 11 links: the base (`base_footprint`), the chassis
(`base_link`, the collision box), four wheels and five fixed links without collision shapes
(imu, top plate, user rail, two bumpers). PyBullet gives each link without an `<inertial>` a mass
of 1 kg, so those links weigh 6 kg in all. In the articulated-body solver every contact row
costs time per link (`btMultiBody::calcAccelerationDeltasMultiDof` is the largest item of a
step in `perf`), and fixed joints add nothing but that cost: they are exactly rigid.

`lumped_urdf()` writes a URDF with the base and four wheels only. The base carries the summed
mass properties of the seven rigidly joined links as PyBullet itself computes them from the
original file (it loads it once in a scratch client): total mass, centre of mass and the full
inertia tensor about it (parallel-axis sums of each link's inertia, which PyBullet derives from
its collision shape), the chassis box at its original place, the wheels at their original joints
with the mass, inertia, friction and contact stiffness/damping PyBullet loaded for them. It is
loaded with URDF_USE_INERTIA_FROM_FILE so these numbers are used as written. The base frame is
the original's (`base_footprint`), so poses read the same; the wheel joints are 0-3 instead of
2-5, and the chassis box is on the base (link -1) instead of link 0.
(PyBullet's own URDF_MERGE_FIXED_LINKS is not used: it places the merged centre of mass at
x = +0.007 m where the links' masses put it at -0.067 m, and the robot then drives differently.)
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as pb
    import pybullet_data

ORIGINAL = "husky/husky.urdf"
WHEEL_ORDER = ("front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel")
_cached: str | None = None


def _fmt(v) -> str:
    return " ".join(_f(x) for x in v)


def _f(x) -> str:
    return repr(float(x))  # round-trips exactly


def _mass_properties():
    """(mass, com, inertia 3x3 about com, wheels, chassis box) of the original, in its base frame at rest."""
    c = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        with quiet_fds():
            r = pb.loadURDF(ORIGINAL, [0, 0, 0], physicsClientId=c)
        parts = []  # (mass, com, inertia about com in the base frame)

        def add(m, diag, pos, orn):
            R = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
            parts.append((m, np.array(pos), R @ np.diag(diag) @ R.T))

        d = pb.getDynamicsInfo(r, -1, physicsClientId=c)
        add(d[0], d[2], *pb.multiplyTransforms((0, 0, 0), (0, 0, 0, 1), d[3], d[4]))
        wheels, chassis = {}, None
        for j in range(pb.getNumJoints(r, physicsClientId=c)):
            info = pb.getJointInfo(r, j, physicsClientId=c)
            d = pb.getDynamicsInfo(r, j, physicsClientId=c)
            ls = pb.getLinkState(r, j, computeForwardKinematics=1, physicsClientId=c)
            if info[2] == pb.JOINT_FIXED:
                add(d[0], d[2], ls[0], ls[1])
                for shape in pb.getCollisionShapeData(r, j, physicsClientId=c):
                    assert shape[2] == pb.GEOM_BOX and chassis is None, "one collision box among the fixed links"
                    # the shape's pose is given relative to the link's inertial frame
                    chassis = (shape[3], pb.multiplyTransforms(ls[0], ls[1], shape[5], shape[6]))
            else:
                wheels[info[1].decode()] = {
                    "frame": ls[4], "com": pb.multiplyTransforms(ls[4], ls[5], (0, 0, 0), (0, 0, 0, 1))[0],
                    "mass": d[0], "inertia": d[2], "inertial": (d[3], d[4]), "axis": info[13],
                    "lateral": d[1], "rolling": d[6], "spinning": d[7], "damping": d[8], "stiffness": d[9],
                }
        m = sum(p[0] for p in parts)
        com = sum(p[0] * p[1] for p in parts) / m
        inertia = np.zeros((3, 3))
        for mi, pi, Ii in parts:
            r_ = pi - com
            inertia += Ii + mi * (r_ @ r_ * np.eye(3) - np.outer(r_, r_))
        return m, com, inertia, wheels, chassis
    finally:
        pb.disconnect(c)


def _urdf_text() -> str:
    m, com, I, wheels, chassis = _mass_properties()
    meshes = Path(pybullet_data.getDataPath()) / "husky" / "meshes"
    (bx, by, bz), (bpos, born) = chassis
    brpy = pb.getEulerFromQuaternion(born)
    z0 = 0.14493  # base_link above base_footprint (chassis_joint), for the visual meshes only
    visuals = [("base_link.stl", (0, 0, z0), (0, 0, 0), "0.1 0.1 0.1 1"),
               ("top_plate.stl", (0, 0, z0), (0, 0, 0), "0.8 0.8 0.0 1"),
               ("user_rail.stl", (0.272, 0, z0 + 0.245), (0, 0, 0), "0.3 0.3 0.3 1"),
               ("bumper.stl", (0.48, 0, z0 + 0.091), (0, 0, 0), "0.3 0.3 0.3 1"),
               ("bumper.stl", (-0.48, 0, z0 + 0.091), (0, 0, 3.14159), "0.3 0.3 0.3 1")]
    out = ['<?xml version="1.0"?>', '<robot name="husky_lumped">', '  <link name="base_footprint">',
           f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{_f(m)}"/>'
           f'<inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" iyy="{_f(I[1, 1])}" iyz="{_f(I[1, 2])}" '
           f'izz="{_f(I[2, 2])}"/></inertial>']
    for mesh, xyz, rpy, rgba in visuals:
        out.append(f'    <visual><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><geometry><mesh filename="{meshes / mesh}"/>'
                   f'</geometry><material name="m_{mesh}_{xyz[0]}"><color rgba="{rgba}"/></material></visual>')
    out.append(f'    <collision><origin xyz="{_fmt(bpos)}" rpy="{_fmt(brpy)}"/><geometry><box size="{_fmt((bx, by, bz))}"/>'
               '</geometry></collision>')
    out.append('  </link>')
    for name in WHEEL_ORDER:
        w = wheels[name]
        ipos, iorn = w["inertial"]
        irpy = pb.getEulerFromQuaternion(iorn)
        out += [f'  <link name="{name}_link">',
                f'    <contact><lateral_friction value="{_f(w["lateral"])}"/><rolling_friction value="{_f(w["rolling"])}"/>'
                f'<spinning_friction value="{_f(w["spinning"])}"/><stiffness value="{_f(w["stiffness"])}"/>'
                f'<damping value="{_f(w["damping"])}"/></contact>',
                f'    <inertial><origin xyz="{_fmt(ipos)}" rpy="{_fmt(irpy)}"/><mass value="{_f(w["mass"])}"/>'
                f'<inertia ixx="{_f(w["inertia"][0])}" ixy="0" ixz="0" iyy="{_f(w["inertia"][1])}" iyz="0" '
                f'izz="{_f(w["inertia"][2])}"/></inertial>',
                f'    <visual><geometry><mesh filename="{meshes / "wheel.stl"}"/></geometry>'
                '<material name="wheel"><color rgba="0.3 0.3 0.3 1"/></material></visual>',
                '    <collision><origin rpy="1.570795 0 0" xyz="0 0 0"/><geometry><cylinder length="0.1143" '
                'radius="0.17775"/></geometry></collision>',
                '  </link>',
                f'  <joint name="{name}" type="continuous"><parent link="base_footprint"/><child link="{name}_link"/>'
                f'<origin xyz="{_fmt(w["frame"])}" rpy="0 0 0"/><axis xyz="{_fmt(w["axis"])}"/></joint>']
    out.append('</robot>')
    return "\n".join(out) + "\n"


def lumped_urdf() -> str:
    """Path of the lumped Husky URDF (written once per content into the temp folder)."""
    global _cached
    if _cached is not None and os.path.exists(_cached):
        return _cached
    text = _urdf_text()
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "llmnav-local-urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"husky_lumped_{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: parallel workers never read a half-written file
    _cached = str(path)
    return _cached
