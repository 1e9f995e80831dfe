"""Export a flexible-joint arm to MuJoCo's MJCF: the Spong model of eq. (4)-(5) as a MuJoCo model.

The export is pure string generation; MuJoCo itself is not needed to call :func:`to_mjcf` (the
tests load its output with ``mujoco.MjModel.from_xml_string`` and hold it to
:mod:`flexjoint.model.dynamics` and :mod:`flexjoint.model.plant`).

How the Spong model maps onto MuJoCo
------------------------------------
Generalised coordinates ``[q_1 .. q_n, theta_1 .. theta_n]`` (``qpos``, in that order; the link
joints are named ``q1 .. qn``, the rotor joints ``theta1 .. thetan``):

- **Links.** One body per link, nested from the base outwards. With each link written as
  ``A_i = Rz(q_i + offset_i) S_i`` (:class:`~flexjoint.model.arm.RigidArm`; ``S_i = Tz(d_i) Tx(a_i)
  Rx(alpha_i)`` for a DH link), body i's frame is the joint frame i turned by
  ``Rz(q_i + offset_i)``, and its hinge turns about the body's z axis. The child body i+1 sits at
  ``S_i Rz(offset_{i+1})`` in body i (body 1 at frame 0 times ``Rz(offset_1)`` in the base
  frame, which is MuJoCo's world), so frame i+1 is ``S_i`` in body i, and the link's centre of
  mass and inertia (held in frame i+1) are mapped into the body frame by that transform. Link hinges have no armature,
  damping, stiffness or limits, so MuJoCo's link block of the mass matrix is D(q) and its bias
  force ``qfrc_bias`` is C(q, q') q' + G(q).
- **Rotors.** Each rotor is a hinge on its own body attached to the world, so the rotors carry
  no gyroscopic or inertial coupling to the links (the Spong assumption) and contribute only
  ``J theta'' + B theta'``: joint ``damping = B`` and ``armature = J - eps``, where ``eps`` is
  the moment of the rotor body (MuJoCo refuses massless moving bodies). The rotor's diagonal
  entry of the mass matrix is therefore ``(J - eps) + eps = J`` up to one rounding; the rotor
  body's mass sits on the fixed hinge axis, so it adds no gravity or bias force.
- **Springs.** One fixed tendon per joint with length ``L_i = r_i theta_i - q_i`` (joint
  coefficients -1 on ``q_i`` and ``r_i`` on ``theta_i``), ``stiffness = K_i`` and
  ``springlength = 0``. Its force ``-K_i L_i`` maps through the coefficients to
  ``K_i (r_i theta_i - q_i)`` on the link and ``-r_i K_i (r_i theta_i - q_i)`` on the rotor.
- **Motors.** A ``motor`` actuator with gear 1 on each rotor joint: ``ctrl_i`` is the motor
  torque ``u_i`` of eq. (5), N m, unlimited. An electric drive becomes a ``dcmotor`` actuator
  (MuJoCo >= 3.7) with ``resistance`` R, ``motorconst`` km (= kb) and, for L > 0,
  ``inductance`` L: ``ctrl_i`` is then the voltage, and MuJoCo's activation ``act_i`` the current.
  With L = 0 MuJoCo's RK4 integrates the same equations as flexjoint's; with L > 0 it advances
  the current by its exact first-order filter and uses the predicted current in every stage
  (``actearly``, forced on for dcmotor), a first-order scheme: the trajectories agree to
  O(dt), not to rounding (tests/test_electric.py gives the numbers).
- Gravity is the arm's; contacts are disabled; geoms are visual only (no collision, and
  ``inertiafromgeom="false"`` keeps them out of the mass properties).

Residual terms (everything in which the MuJoCo model differs from eq. (4)-(5)):

- floating-point rounding only, in the mass matrix (``J`` is rebuilt as ``(J - eps) + eps``,
  the DH rotations are written as quaternions, and MuJoCo diagonalises each ``fullinertia``),
  of relative order 1e-15;
- a link whose joint axis and every joint axis before it are parallel (e.g. the first link, or
  every link of a planar arm) only ever spins about that axis, so only its moment of inertia
  about the axis, I_zz in the body frame, enters D, C and G. If its tensor is not physically
  realisable by a rigid body (principal moments violate A + B >= C, which MuJoCo rejects; the
  Puma's link 1 and the planar preset are such), it is replaced by the dynamically equivalent
  ``I_zz * eye(3)``, and the XML says so in a comment. A non-realisable tensor on any other link
  changes the dynamics and cannot be exported: it is an :class:`~flexjoint.util.errors.InputError`
  (the Puma's link 3 is one: Corke's moments 0.066, 0.086, 0.0125 kg m^2 violate
  A + B >= C). :func:`realisable_inertias` returns the arm with such tensors moved to the nearest
  realisable one, which both flexjoint and MuJoCo can then simulate.

Not exported: model error, payload and disturbances are scenario conditions, not part of a
:class:`~flexjoint.model.arm.FlexibleArm` (a payload already merged into the arm with
:meth:`~flexjoint.model.arm.RigidArm.with_payload` is exported like any link).
"""

from __future__ import annotations

import math
from dataclasses import replace
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ..util.errors import InputError
from .arm import FlexibleArm, RigidArm

#: MuJoCo integrators accepted by :func:`to_mjcf` (``option/integrator``).
INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")

#: The rotor body's moment about each axis as a fraction of J (MuJoCo needs it > 1e-15 kg m^2).
_ROTOR_INERTIA_FRACTION = 1e-6
#: The rotor body's mass, kg: it sits on the fixed hinge axis, so it enters no equation.
_ROTOR_MASS = 1e-6
#: Relative margin of the triangle-inequality check A + B >= C on principal moments.
_TRIANGLE_MARGIN = 1e-9
#: |sin(alpha)| below which two consecutive joint axes count as parallel.
_PARALLEL_TOL = 1e-12


def _num(x: float) -> str:
    """Shortest decimal that round-trips to the same double (so MuJoCo reads the exact value)."""
    x = float(x)
    if x == 0.0:
        return "0"  # also turns -0.0 into 0
    return repr(x)


def _vec(v) -> str:
    return " ".join(_num(x) for x in np.asarray(v, dtype=float).reshape(-1))


def _rz4(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


def _quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), MuJoCo's order, of a rotation matrix (w >= 0)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    quat = np.array([w, x, y, z])
    quat = -quat if w < 0 else quat
    return np.where(np.abs(quat) < 1e-16, 0.0, quat)


def _placement(pos: np.ndarray, quat: np.ndarray) -> str:
    attrs = []
    if np.any(pos != 0.0):
        attrs.append(f'pos="{_vec(pos)}"')
    if not (quat[0] == 1.0 and np.all(quat[1:] == 0.0)):
        attrs.append(f'quat="{_vec(quat)}"')
    return (" " + " ".join(attrs)) if attrs else ""


def _realisable(inertia: np.ndarray, margin: float) -> bool:
    """Whether the principal moments satisfy the triangle inequality A + B >= C."""
    e = np.sort(np.linalg.eigvalsh(inertia))
    return bool(e[0] + e[1] >= e[2] * (1.0 + margin))


def _spins_about_fixed_axis(rigid: RigidArm) -> list[bool]:
    """Per link: whether its joint axis and every joint axis before it stay parallel for every q
    (every earlier S_i maps z to +-z, e.g. DH twists 0 or pi), so that the link only ever spins
    about one direction."""
    flags, parallel = [], True
    for static in rigid._static:
        flags.append(parallel)
        parallel = parallel and abs(abs(static[2, 2]) - 1.0) <= _PARALLEL_TOL
    return flags


def realisable_inertias(arm: FlexibleArm) -> FlexibleArm:
    """The arm with every inertia tensor that :func:`to_mjcf` would reject made realisable.

    A rigid body's principal moments satisfy A + B >= C; MuJoCo refuses tensors that do not.
    For each link whose tensor violates it and whose inertia enters the dynamics beyond one
    moment (see the module docstring), the principal moments are moved to the nearest realisable
    ones (Euclidean distance between the moment triples), principal axes kept: with deficit
    ``delta = C - A - B > 0`` (plus a margin of 1e-9 times the trace), A and B grow and C
    shrinks by ``delta / 3``. Every other link, the COMs and the masses are unchanged. The
    dynamics of the result differ from ``arm``'s; simulate the result on both sides.

    Parameters
    ----------
    arm : FlexibleArm

    Returns
    -------
    FlexibleArm
        ``arm`` itself if nothing needed changing, otherwise a copy (same drive).
    """
    if not isinstance(arm, FlexibleArm):
        raise InputError("arm", f"must be a FlexibleArm (rigid arm + drive), got {type(arm).__name__}")
    links = list(arm.rigid.links)
    changed = False
    for i, (link, spins) in enumerate(zip(links, _spins_about_fixed_axis(arm.rigid))):
        if spins or _realisable(link.inertia, 0.0):
            continue
        e, v = np.linalg.eigh(link.inertia)  # ascending: e[2] is C
        delta = e[2] - e[0] - e[1] + 1e-9 * e.sum()
        e = e + delta / 3.0 * np.array([1.0, 1.0, -1.0])
        inertia = v @ np.diag(e) @ v.T
        links[i] = replace(link, inertia=0.5 * (inertia + inertia.T))
        changed = True
    if not changed:
        return arm
    return FlexibleArm(replace(arm.rigid, links=tuple(links)), arm.drive)


def _body_inertia(rigid: RigidArm, index: int, spins_about_z: bool) -> tuple[np.ndarray, np.ndarray, str | None]:
    """COM and inertia of link ``index`` in its MuJoCo body frame (frame i+1 is S_i in it), and a
    note if the tensor was replaced."""
    static = rigid._static[index]
    rot = static[:3, :3]
    com = rot @ rigid._com[index] + static[:3, 3]
    inertia = rot @ rigid._inertia[index] @ rot.T
    inertia = 0.5 * (inertia + inertia.T)
    label = rigid.links[index].name or f"link{index + 1}"
    if spins_about_z:
        if not _realisable(inertia, _TRIANGLE_MARGIN):
            izz = float(inertia[2, 2])
            note = (f"{label}: inertia tensor violates (or sits on) A + B >= C, which MuJoCo rejects; it only ever "
                    f"spins about its joint axis, so it is replaced by the dynamically equivalent "
                    f"I_zz * eye(3), I_zz = {_num(izz)} kg m^2 about the joint axis through the COM")
            return com, izz * np.eye(3), note
    elif not _realisable(inertia, 0.0):
        e = np.sort(np.linalg.eigvalsh(inertia))
        raise InputError(
            f"{label}.inertia",
            f"principal moments {e[0]:.6g}, {e[1]:.6g}, {e[2]:.6g} kg m^2 violate A + B >= C, which no rigid "
            "body has and MuJoCo rejects; give a realisable tensor, or export "
            "flexjoint.model.mjcf.realisable_inertias(arm), the nearest realisable arm")
    return com, inertia, None


def _inertial(com: np.ndarray, mass: float, inertia: np.ndarray) -> str:
    off = inertia[[0, 0, 1], [1, 2, 2]]
    if np.all(off == 0.0):
        tensor = f'diaginertia="{_vec(np.diag(inertia))}"'
    else:  # M(1,1), M(2,2), M(3,3), M(1,2), M(1,3), M(2,3)
        tensor = f'fullinertia="{_vec([inertia[0, 0], inertia[1, 1], inertia[2, 2], *off])}"'
    return f'<inertial pos="{_vec(com)}" mass="{_num(mass)}" {tensor}/>'


def to_mjcf(arm: FlexibleArm, *, timestep: float, integrator: str = "RK4", v_max=None) -> str:
    """MJCF XML of a flexible-joint arm: the Spong model of eq. (4)-(5) as a MuJoCo model.

    Link chain from the arm's joint frames (DH or general; link masses, centres of mass and full inertia
    tensors), one world-mounted rotor hinge per joint (``armature`` J, ``damping`` B), one fixed
    tendon spring per joint (length ``r theta - q``, ``stiffness`` K) and one ``motor``
    actuator (gear 1) per rotor; gravity from the arm, contacts disabled. The module docstring
    gives the mapping and the (rounding-level) residual terms.

    Parameters
    ----------
    arm : FlexibleArm
        The arm and its drives.
    timestep : float
        MuJoCo's ``option/timestep``, s, > 0.
    v_max : float or array_like, optional
        An electric drive's supply limit, V: the ``ctrlrange`` of its ``dcmotor`` actuators.
    integrator : {"RK4", "Euler", "implicit", "implicitfast"}
        MuJoCo's ``option/integrator``. ``"RK4"`` (the default) is the classical fixed-step
        4-stage Runge-Kutta method, as flexjoint's ``rk4`` solver; with the others MuJoCo
        integrates the rotor damping (and, for the implicit ones, the tendon spring) implicitly.

    Returns
    -------
    str
        The MJCF document. Generalised coordinates are ``[q_1..q_n, theta_1..theta_n]`` (joints
        ``q<i>`` and ``theta<i>``); tendons ``spring<i>``; actuators ``motor<i>`` (``ctrl`` in
        the same order, the motor torques in N m).

    Raises
    ------
    InputError
        If ``arm`` is not a FlexibleArm, ``timestep`` is not a positive finite number,
        ``integrator`` is not one of the above, or a link whose inertia enters the dynamics
        beyond its moment about one fixed direction has a tensor no rigid body has (principal
        moments violating A + B >= C; MuJoCo rejects those).

    Examples
    --------
    >>> from flexjoint.model.presets import paper_arm
    >>> xml = to_mjcf(paper_arm(), timestep=2.5e-4)
    >>> xml.startswith("<mujoco")
    True
    """
    if not isinstance(arm, FlexibleArm):
        raise InputError("arm", f"must be a FlexibleArm (rigid arm + drive), got {type(arm).__name__}")
    try:
        dt = float(timestep)
    except (TypeError, ValueError):
        raise InputError("timestep", f"must be a positive number of seconds, got {timestep!r}") from None
    if not (math.isfinite(dt) and dt > 0.0):
        raise InputError("timestep", f"must be a positive finite number of seconds, got {timestep!r}")
    if integrator not in INTEGRATORS:
        raise InputError("integrator", f"unknown MuJoCo integrator {integrator!r}; choose one of {list(INTEGRATORS)}")

    rigid, drive, n = arm.rigid, arm.drive, arm.n
    if drive.coulomb:
        raise InputError("drive.Fc", "MuJoCo has no smooth Coulomb friction (its frictionloss is a hard constraint); "
                                     "export the drive without drive.Fc and drive.friction_velocity")
    if drive.electric and not np.allclose(drive.km, drive.kb, rtol=1e-12, atol=0):
        raise InputError("drive.km", "MuJoCo's dcmotor has one motor constant (km = kb, as in SI units); this drive "
                                     f"has km = {drive.km.tolist()} and kb = {drive.kb.tolist()}")
    if v_max is not None:
        if not drive.electric:
            raise InputError("v_max", "is the supply limit of an electric drive; this arm takes motor torque")
        v_max = np.broadcast_to(np.asarray(v_max, dtype=float), (n,))
    notes: list[str] = []
    lines = [
        f"<mujoco model={quoteattr('flexjoint-' + rigid.name)}>",
        "  <!-- Spong flexible-joint model exported by flexjoint.model.mjcf.to_mjcf: qpos = [q_1..q_n, theta_1..theta_n];",
        "       D(q) q'' + C q' + G = K (r theta - q),  J theta'' + B theta' + r K (r theta - q) = ctrl -->",
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_num(dt)}" integrator="{integrator}" gravity="{_vec(rigid.gravity)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <default>",
        '    <geom contype="0" conaffinity="0" group="1" rgba="0.7 0.7 0.8 1"/>',
        "  </default>",
        "  <worldbody>",
    ]

    # link chain: body i = frame i turned by Rz(q_i + offset_i); joint i about its z axis; the
    # next body sits at S_i Rz(offset_{i+1}) in it
    spins = _spins_about_fixed_axis(rigid)
    indent = "    "
    place = (np.eye(4) if rigid._frame0 is None else rigid._frame0) @ _rz4(rigid._offset[0])
    for i in range(n):
        com, inertia, note = _body_inertia(rigid, i, spins_about_z=spins[i])
        if note:
            notes.append(note)
            lines.append(f"{indent}<!-- {escape(note).replace('--', '-')} -->")
        lines.append(f'{indent}<body name="link{i + 1}"{_placement(place[:3, 3], _quat(place[:3, :3]))}>')
        inner = indent + "  "
        lines.append(f'{inner}<joint name="q{i + 1}" type="hinge" axis="0 0 1" armature="0" damping="0"/>')
        lines.append(f"{inner}{_inertial(com, rigid._mass[i], inertia)}")
        tip = rigid._static[i][:3, 3]
        size = 0.02
        if np.linalg.norm(tip) > 1e-9:
            lines.append(f'{inner}<geom type="capsule" size="{size}" fromto="0 0 0 {_vec(tip)}"/>')
        lines.append(f'{inner}<geom type="sphere" size="{1.5 * size}" pos="{_vec(com)}" rgba="0.9 0.5 0.2 1"/>')
        if i + 1 < n:
            place = rigid._static[i] @ _rz4(rigid._offset[i + 1])
        indent = inner
    for _ in range(n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")

    # rotors: world-mounted hinges, no coupling to the links but through the tendon springs
    for i in range(n):
        eps = _ROTOR_INERTIA_FRACTION * float(drive.J[i])
        lines += [
            f'    <body name="rotor{i + 1}" pos="{_vec([-0.3, 0.15 * i, 0.0])}">',
            f'      <joint name="theta{i + 1}" type="hinge" axis="0 0 1" armature="{_num(drive.J[i] - eps)}" '
            f'damping="{_num(drive.B[i])}"/>',
            f'      <inertial pos="0 0 0" mass="{_num(_ROTOR_MASS)}" diaginertia="{_vec([eps, eps, eps])}"/>',
            '      <geom type="cylinder" size="0.03 0.01" rgba="0.3 0.5 0.9 1"/>',
            "    </body>",
        ]
    lines.append("  </worldbody>")

    lines.append("  <tendon>")
    for i in range(n):
        lines += [
            f'    <fixed name="spring{i + 1}" stiffness="{_num(drive.K[i])}" springlength="0">',
            f'      <joint joint="q{i + 1}" coef="-1"/>',
            f'      <joint joint="theta{i + 1}" coef="{_num(drive.r[i])}"/>',
            "    </fixed>",
        ]
    lines.append("  </tendon>")

    lines.append("  <actuator>")
    for i in range(n):
        if not drive.electric:
            lines.append(f'    <motor name="motor{i + 1}" joint="theta{i + 1}" gear="1"/>')
            continue
        inductance = f' inductance="{_num(drive.L[i])} 0"' if drive.inductive else ""
        limit = "" if v_max is None else f' ctrllimited="true" ctrlrange="{_num(-v_max[i])} {_num(v_max[i])}"'
        lines.append(f'    <dcmotor name="motor{i + 1}" joint="theta{i + 1}" gear="1" resistance="{_num(drive.R[i])}" '
                     f'motorconst="{_num(drive.km[i])}"{inductance}{limit}/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"
