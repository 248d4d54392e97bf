"""URDF generator for the project's own Franka Emika Panda model (no pydrake import).

The model is written by this module from the published numbers of
:mod:`~dnnism_drake.plants.panda.parameters`; no third-party model file, mesh or code is
used. What goes in:

* kinematics: joint origins from the modified-DH table C.2, xyz = (a, -sin(alpha) d,
  cos(alpha) d), rpy = (alpha, 0, 0), written at full double precision (so cos(pi/2) d
  appears as 1.9e-17, exactly the term of (4.5)), so that the URDF reproduces eq. (4.5) to
  round-off; link frame ``panda_link{i}`` = DH frame i;
* limits: Table C.1 position, velocity, effort (87/12 N m) and ``drake:acceleration``;
* inertials: Gaz et al. p-hat (CoM in frame i, barycentric tensor), optionally a custom
  table of the same form, optionally scaled per link;
* reflected rotor inertia: a SimpleTransmission per joint whose actuator carries
  ``drake:rotor_inertia`` and ``drake:gear_ratio`` (FR3 values, ratio 100). This tag is the
  project's single reflected-inertia mechanism (switch ``reflected_inertia``);
* frames: the fixed flange ``panda_link8`` (0.107 m along z7), the Franka Hand TCP
  ``panda_ee`` (flange rotated -pi/4 about z, plus 0.1034 m), a payload body
  ``panda_payload`` welded to the flange (a point mass whose mass/CoM can be changed in a
  Context, see :func:`~dnnism_drake.plants.panda.station.set_payload`) and, optionally, the
  Franka Hand ``panda_hand`` with fixed fingers;
* geometry: our own primitives (cylinders, capsules, spheres, boxes), white links,
  dark-grey joint caps, a dark flange; collision shapes are the white primitives (caps are
  visual only), with filters for the non-adjacent links whose shapes overlap;
* locked joints (the planar variant of Sec. 6.1.4): a locked joint is written as ``fixed``
  with its angle folded into the origin rpy, so it works for continuous plants too.

Regenerate the committed file with ``python -m dnnism_drake.plants.panda.model --write``
(or ``python tools/generate_panda_urdf.py``); a test asserts that the committed file equals
:func:`generate_panda_urdf` with default arguments.

Notes:
    Link 0 (the base) has no inertial: it is welded to the world and [Gaz19] gives none.
    c1z = 0 (the paper's "don't care"): it has no effect on fixed-base dynamics.
    The payload is a point mass (zero rotational inertia about its CoM) [NOT IN DISS.].
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.kinematics import joint_origin, matrix_to_rpy, rot_x, rot_z

#: The committed default model (``generate_panda_urdf()`` output).
DEFAULT_URDF_PATH = Path(__file__).resolve().parent / "models" / "panda_arm.urdf"

_HALF_PI = math.pi / 2

# ----------------------------------------------------------------------------- materials
MATERIALS = {
    "panda_white": (0.95, 0.95, 0.95, 1.0),
    "panda_light_grey": (0.80, 0.81, 0.83, 1.0),
    "panda_dark_grey": (0.22, 0.22, 0.24, 1.0),
    "panda_flange": (0.10, 0.10, 0.11, 1.0),
}

# ----------------------------------------------------------------------------- geometry
# A shape: (kind, dims, xyz, rpy, material, collide). kind in {"cylinder", "capsule",
# "sphere", "box"}; cylinders/capsules have their axis along the local z; dims =
# (radius, length), (radius,), or (x, y, z). Coordinates are in the link frame [m].
# material None = collision only; collide False = visual only.

_AX = {"x": (0.0, _HALF_PI, 0.0), "y": (-_HALF_PI, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}


def _cyl(r, length, xyz, axis="z", mat="panda_white", collide=True):
    return ("cylinder", (r, length), tuple(xyz), _AX[axis], mat, collide)


def _cap(r, length, xyz, axis="z", mat="panda_white", collide=True):
    return ("capsule", (r, length), tuple(xyz), _AX[axis], mat, collide)


def _disc(r, thickness, xyz, axis, mat="panda_dark_grey"):
    """A joint cap / ring: a thin visual-only cylinder."""
    return ("cylinder", (r, thickness), tuple(xyz), _AX[axis], mat, False)


def _segment(r, p1, p2, mat="panda_white", collide=True):
    """A capsule whose axis runs from p1 to p2 (the end spheres are centred at p1 and p2)."""
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    d = p2 - p1
    length = float(np.linalg.norm(d))
    u = d / length
    # Rotation taking e_z to u: about e_z x u by acos(u_z).
    axis = np.cross([0.0, 0.0, 1.0], u)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        R = np.eye(3) if u[2] > 0 else rot_x(math.pi)
    else:
        k = axis / s
        ang = math.atan2(s, u[2])
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
    mid = tuple(float(v) for v in 0.5 * (p1 + p2))
    return ("capsule", (r, length), mid, matrix_to_rpy(R), mat, collide)


def _box(size, xyz, mat="panda_white", collide=True, rpy=(0.0, 0.0, 0.0)):
    return ("box", tuple(size), tuple(xyz), tuple(rpy), mat, collide)


def _sphere(r, xyz, mat="panda_white", collide=True):
    return ("sphere", (r,), tuple(xyz), (0.0, 0.0, 0.0), mat, collide)


# Our own primitive approximation of the Panda's shell, link by link (sizes informed by the
# published collision spheres/capsules of panda-parameters §10, radius ~0.06 m on the arm,
# ~0.045-0.05 m on the wrist). Each joint i is drawn as a housing cylinder along its axis on
# the parent and/or child side, with a dark cap on the outer face.
LINK_GEOMETRY: dict[str, list] = {
    "panda_link0": [
        _box((0.30, 0.22, 0.012), (-0.055, 0.0, 0.006), mat="panda_dark_grey", collide=False),
        _cyl(0.075, 0.14, (0.0, 0.0, 0.07)),
        _segment(0.062, (-0.125, 0.0, 0.068), (-0.035, 0.0, 0.068)),
        _disc(0.066, 0.012, (0.0, 0.0, 0.146), "z"),
    ],
    "panda_link1": [
        _cyl(0.062, 0.14, (0.0, 0.0, -0.123)),
        _segment(0.062, (0.0, 0.0, -0.07), (0.0, -0.035, 0.0)),
        _cyl(0.062, 0.13, (0.0, -0.06, 0.0), "y"),
        _disc(0.052, 0.008, (0.0, -0.128, 0.0), "y"),
    ],
    "panda_link2": [
        _cyl(0.062, 0.09, (0.0, 0.0, 0.04)),
        _disc(0.052, 0.008, (0.0, 0.0, 0.088), "z"),
        _segment(0.060, (0.0, 0.0, 0.0), (0.0, -0.19, 0.0)),
    ],
    "panda_link3": [
        _disc(0.064, 0.010, (0.0, 0.0, -0.12), "z", mat="panda_light_grey"),
        _segment(0.060, (0.0, 0.0, -0.115), (0.0, 0.0, -0.03)),
        _segment(0.058, (0.0, 0.0, -0.03), (0.0825, 0.02, 0.0)),
        _cyl(0.060, 0.10, (0.0825, 0.045, 0.0), "y"),
        _disc(0.050, 0.008, (0.0825, 0.098, 0.0), "y"),
    ],
    "panda_link4": [
        _cyl(0.060, 0.10, (0.0, 0.0, 0.05)),
        _disc(0.050, 0.008, (0.0, 0.0, 0.103), "z"),
        _segment(0.058, (0.0, 0.0, 0.04), (-0.0825, 0.03, 0.02)),
        _segment(0.058, (-0.0825, 0.03, 0.02), (-0.0825, 0.11, 0.0)),
        _disc(0.060, 0.010, (-0.0825, 0.12, 0.0), "y", mat="panda_light_grey"),
    ],
    "panda_link5": [
        _segment(0.058, (0.0, 0.0, -0.255), (0.0, 0.01, -0.19)),
        _segment(0.045, (0.0, 0.04, -0.20), (0.0, 0.07, -0.05)),
        _segment(0.050, (0.0, 0.0, -0.205), (0.0, 0.055, -0.19)),
        _cyl(0.055, 0.10, (0.0, 0.05, 0.0), "y"),
        _disc(0.046, 0.008, (0.0, 0.103, 0.0), "y"),
    ],
    "panda_link6": [
        _cyl(0.055, 0.06, (0.0, 0.0, 0.03)),
        _segment(0.048, (0.0, 0.0, 0.035), (0.088, 0.02, 0.035)),
        _cyl(0.048, 0.09, (0.088, 0.025, 0.0), "y"),
        _disc(0.042, 0.008, (0.088, 0.072, 0.0), "y"),
    ],
    "panda_link7": [
        _disc(0.049, 0.008, (0.0, 0.0, -0.006), "z", mat="panda_light_grey"),
        _cyl(0.045, 0.085, (0.0, 0.0, 0.0425), mat="panda_light_grey"),
        # The pilot/LED housing on the side of link 7 (capsule along x rotated +pi/4 about z7).
        _segment(0.025, (0.03 * math.cos(math.pi / 4), 0.03 * math.sin(math.pi / 4), 0.075),
                 (0.07 * math.cos(math.pi / 4), 0.07 * math.sin(math.pi / 4), 0.075),
                 mat="panda_light_grey"),
    ],
    "panda_link8": [
        _cyl(0.042, 0.022, (0.0, 0.0, -0.011), mat="panda_flange"),
    ],
}

#: Franka Hand (fixed fingers), in the hand frame = flange rotated -pi/4 about z.
HAND_GEOMETRY = [
    _cyl(0.036, 0.012, (0.0, 0.0, 0.006), mat="panda_dark_grey", collide=False),
    _box((0.065, 0.20, 0.048), (0.0, 0.0, 0.036), mat=None),
    _cap(0.0325, 0.135, (0.0, 0.0, 0.036), "y", mat="panda_white", collide=False),
    _box((0.020, 0.018, 0.046), (0.0, 0.030, 0.082), mat="panda_dark_grey"),
    _box((0.020, 0.018, 0.046), (0.0, -0.030, 0.082), mat="panda_dark_grey"),
]

#: Non-adjacent link pairs excluded from collision checks (Drake filters parent/child pairs
#: itself). Found by sampling 2000 configurations within the limits: link 5 and link 7
#: overlap in every configuration (the wrist primitives interpenetrate around joint 6), and
#: the hand overlaps link 5 near q6 = 0 (the real forearm has a recess there that our
#: capsule does not). Every other overlap found was a genuine fold-over self-collision.
COLLISION_FILTER_PAIRS: tuple[tuple[str, str], ...] = (
    ("panda_link5", "panda_link7"),
    ("panda_link5", "panda_hand"),
)


# ----------------------------------------------------------------------------- writer
def _f(x) -> str:
    """A float at full double precision (shortest round-trip repr), no negative zero."""
    v = float(x)
    if v == 0.0:
        v = 0.0
    return repr(v)


def _v(values) -> str:
    return " ".join(_f(v) for v in values)


def _g(values) -> str:
    """Geometry numbers at 12 significant digits: they need no more, and this keeps the
    committed file independent of last-bit differences of numpy's trigonometry."""
    return " ".join(_f(float(f"{float(v):.12g}")) for v in values)


def _geometry_xml(kind: str, dims) -> str:
    if kind == "cylinder":
        return f'<cylinder radius="{_g(dims[:1])}" length="{_g(dims[1:])}"/>'
    if kind == "capsule":
        return f'<drake:capsule radius="{_g(dims[:1])}" length="{_g(dims[1:])}"/>'
    if kind == "sphere":
        return f'<sphere radius="{_g(dims[:1])}"/>'
    if kind == "box":
        return f'<box size="{_g(dims)}"/>'
    raise ValueError(f"unknown shape kind {kind!r}")


def _shapes_xml(link: str, shapes, *, visual: bool, collision: bool) -> list[str]:
    out = []
    for k, (kind, dims, xyz, rpy, mat, collide) in enumerate(shapes):
        origin = f'<origin xyz="{_g(xyz)}" rpy="{_g(rpy)}"/>'
        geom = _geometry_xml(kind, dims)
        if visual and mat is not None:
            out.append(f'    <visual name="{link}_visual{k}">\n      {origin}\n'
                       f'      <geometry>{geom}</geometry>\n      <material name="{mat}"/>\n'
                       f'    </visual>')
        if collision and collide:
            out.append(f'    <collision name="{link}_collision{k}">\n      {origin}\n'
                       f'      <geometry>{geom}</geometry>\n    </collision>')
    return out


def _inertial_xml(mass, com, inertia6, rpy=(0.0, 0.0, 0.0)) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia6
    return (f'    <inertial>\n      <origin xyz="{_v(com)}" rpy="{_v(rpy)}"/>\n'
            f'      <mass value="{_f(mass)}"/>\n'
            f'      <inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" iyy="{_f(iyy)}" '
            f'iyz="{_f(iyz)}" izz="{_f(izz)}"/>\n    </inertial>')


def _link_xml(name: str, inertial: str | None, shapes, *, visual, collision) -> str:
    body = [] if inertial is None else [inertial]
    body += _shapes_xml(name, shapes, visual=visual, collision=collision)
    if not body:
        return f'  <link name="{name}"/>'
    return f'  <link name="{name}">\n' + "\n".join(body) + "\n  </link>"


def _fixed_joint_xml(name, parent, child, xyz, rpy) -> str:
    return (f'  <joint name="{name}" type="fixed">\n'
            f'    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n  </joint>')


def scaled_inertials(inertials=None, mass_scale=None, inertia_scale=None) -> np.ndarray:
    """The (7, 10) inertial table after per-link scaling.

    Args:
        inertials: a (7, 10) table (rows (m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz));
            default the Gaz et al. p-hat set.
        mass_scale: 7 factors multiplying the link masses (CoM and barycentric inertia
            unchanged); default all 1.
        inertia_scale: 7 factors multiplying the barycentric inertia tensors; default all 1.
    """
    table = P.inertial_table(inertials).copy()
    if table.shape != (P.NUM_JOINTS, 10):
        raise ValueError(f"inertial table has shape {table.shape}; expected (7, 10)")
    ms = np.ones(P.NUM_JOINTS) if mass_scale is None else np.asarray(mass_scale, float)
    js = np.ones(P.NUM_JOINTS) if inertia_scale is None else np.asarray(inertia_scale, float)
    table[:, 0] *= ms
    table[:, 4:] *= js[:, None]
    return table


def generate_panda_urdf(
    *,
    robot_name: str = "panda",
    reflected_inertia: bool = True,
    inertials=None,
    mass_scale: Sequence[float] | None = None,
    inertia_scale: Sequence[float] | None = None,
    locked_joints: Mapping[int, float] | None = None,
    hand: bool = False,
    payload_mass: float = 0.0,
    payload_com: Sequence[float] = (0.0, 0.0, 0.0),
    visual: bool = True,
    collision: bool = True,
) -> str:
    """Returns the Panda URDF text generated from the published numbers.

    Args:
        robot_name: the ``<robot name>``, which becomes the Drake model-instance name.
        reflected_inertia: write ``drake:rotor_inertia``/``drake:gear_ratio`` (FR3 values,
            ratio 100) in each joint's transmission actuator, so that Drake adds
            rotor_inertia * 100**2 to diag M(q).
        inertials: a (7, 10) inertial table of the Gaz et al. form; default Gaz p-hat.
        mass_scale: 7 link-mass factors (see :func:`scaled_inertials`).
        inertia_scale: 7 barycentric-inertia factors.
        locked_joints: {joint number 1..7: angle [rad]}; these joints are written as
            ``fixed`` with the angle folded into the origin (no actuator, no rotor term).
        hand: add the Franka Hand (0.73 kg, fixed fingers) on the flange.
        payload_mass: mass [kg] of the ``panda_payload`` point mass welded to the flange.
        payload_com: its position in the flange frame [m].
        visual: write ``<visual>`` elements.
        collision: write ``<collision>`` elements and the collision filter groups.
    """
    table = scaled_inertials(inertials, mass_scale, inertia_scale)
    locked = {int(k): float(v) for k, v in (locked_joints or {}).items()}
    for k in locked:
        if not 1 <= k <= P.NUM_JOINTS:
            raise ValueError(f"locked joint {k!r} must be in 1..7")

    lines = [
        '<?xml version="1.0"?>',
        "<!-- Franka Emika Panda (FER), generated by dnnism_drake.plants.panda.model from",
        "     published numbers: modified-DH table C.2, limits C.1, Gaz et al. (RA-L 2019) p-hat",
        "     inertials, FR3 reflected rotor inertia; primitive geometry of our own.",
        f"     Options: reflected_inertia={reflected_inertia}, hand={hand}, "
        f"locked_joints={sorted(locked.items())}. Do not edit by hand. -->",
        f'<robot name="{robot_name}" xmlns:drake="http://drake.mit.edu">',
    ]
    for name, rgba in MATERIALS.items():
        lines.append(f'  <material name="{name}"><color rgba="{_v(rgba)}"/></material>')

    # Links.
    lines.append(_link_xml("panda_link0", None, LINK_GEOMETRY["panda_link0"],
                           visual=visual, collision=collision))
    for i in range(1, P.NUM_JOINTS + 1):
        row = table[i - 1]
        inertial = _inertial_xml(row[0], row[1:4], row[4:10])
        lines.append(_link_xml(f"panda_link{i}", inertial, LINK_GEOMETRY[f"panda_link{i}"],
                               visual=visual, collision=collision))
    lines.append(_link_xml("panda_link8", None, LINK_GEOMETRY["panda_link8"],
                           visual=visual, collision=collision))
    lines.append(_link_xml("panda_ee", None, [], visual=False, collision=False))
    pm = float(payload_mass)
    lines.append(_link_xml("panda_payload", _inertial_xml(pm, payload_com, (0.0,) * 6), [],
                           visual=False, collision=False))
    if hand:
        # Hand inertial given in flange axes; the hand frame is the flange rotated -pi/4.
        R_HF = rot_z(-P.EE_YAW)
        com_h = R_HF @ np.asarray(P.HAND_COM_F)
        ix, iy, iz = P.HAND_INERTIA_F
        inertial = _inertial_xml(P.HAND_MASS, com_h, (ix, 0.0, 0.0, iy, 0.0, iz),
                                 rpy=(0.0, 0.0, -P.EE_YAW))
        lines.append(_link_xml("panda_hand", inertial, HAND_GEOMETRY,
                               visual=visual, collision=collision))

    # Joints.
    for i in range(1, P.NUM_JOINTS + 1):
        xyz, rpy = joint_origin(i)
        parent, child = f"panda_link{i - 1}", f"panda_link{i}"
        if i in locked:
            R = rot_x(rpy[0]) @ rot_z(locked[i])
            lines.append(_fixed_joint_xml(f"panda_joint{i}", parent, child, xyz, matrix_to_rpy(R)))
            continue
        j = i - 1
        lines.append(
            f'  <joint name="panda_joint{i}" type="revolute">\n'
            f'    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_f(P.Q_MIN[j])}" upper="{_f(P.Q_MAX[j])}" '
            f'effort="{_f(P.TAU_MAX[j])}" velocity="{_f(P.V_MAX[j])}" '
            f'drake:acceleration="{_f(P.A_MAX[j])}"/>\n'
            f'  </joint>')
    xyz, rpy = joint_origin(8)
    lines.append(_fixed_joint_xml("panda_joint8", "panda_link7", "panda_link8", xyz, rpy))
    lines.append(_fixed_joint_xml("panda_ee_joint", "panda_link8", "panda_ee",
                                  (0.0, 0.0, P.EE_OFFSET), (0.0, 0.0, P.EE_YAW)))
    lines.append(_fixed_joint_xml("panda_payload_joint", "panda_link8", "panda_payload",
                                  (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    if hand:
        lines.append(_fixed_joint_xml("panda_hand_joint", "panda_link8", "panda_hand",
                                      (0.0, 0.0, 0.0), (0.0, 0.0, P.EE_YAW)))

    # Transmissions (one actuator per free joint).
    for i in range(1, P.NUM_JOINTS + 1):
        if i in locked:
            continue
        rotor = ""
        if reflected_inertia:
            rotor = (f'\n      <drake:rotor_inertia value="{_f(P.ROTOR_INERTIA[i - 1])}"/>'
                     f'\n      <drake:gear_ratio value="{_f(P.GEAR_RATIO)}"/>')
        lines.append(
            f'  <transmission name="panda_transmission{i}">\n'
            f'    <type>transmission_interface/SimpleTransmission</type>\n'
            f'    <joint name="panda_joint{i}">\n'
            f'      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>\n'
            f'    </joint>\n'
            f'    <actuator name="panda_motor{i}">{rotor}\n    </actuator>\n'
            f'  </transmission>')

    # Collision filters for overlapping non-adjacent primitives.
    if collision:
        present = {f"panda_link{i}" for i in range(9)} | ({"panda_hand"} if hand else set())
        for a, b in COLLISION_FILTER_PAIRS:
            if a in present and b in present:
                g = f"filter_{a}_{b}"
                lines.append(
                    f'  <drake:collision_filter_group name="{g}">\n'
                    f'    <drake:member link="{a}"/>\n    <drake:member link="{b}"/>\n'
                    f'    <drake:ignored_collision_filter_group name="{g}"/>\n'
                    f'  </drake:collision_filter_group>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """``python -m dnnism_drake.plants.panda.model [--write | --check] [--out PATH]``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the committed default URDF")
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed URDF is stale")
    ap.add_argument("--out", type=Path, default=DEFAULT_URDF_PATH)
    args = ap.parse_args(argv)
    text = generate_panda_urdf()
    if args.check:
        ok = args.out.is_file() and args.out.read_text() == text
        print(f"{args.out}: {'up to date' if ok else 'STALE (run with --write)'}")
        return 0 if ok else 1
    if args.write:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
