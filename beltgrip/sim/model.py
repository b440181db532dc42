"""The MuJoCo model of the belt gripper, generated from the hand file and one object.

Planar scene seen from the camera: X right, Y up (gravity -Y), Z toward the camera; the
object's mid-plane is Z = 0, so its visible face is at Z = +thickness/2. MuJoCo works in
SI units (m, kg, s); the hand file and messages are in mm.

Bodies and joints
- `finger_l`, `finger_r`: slide joints along X whose coordinate IS the finger position of
  HandState (the X of the belt's undeflected contact surface). Each is driven as the real
  one is: an XL330 in velocity mode through a lead screw. The screw (efficiency < 0.5) is
  not back-drivable, and the 288:1 gearbox reflects an enormous inertia through it, so the
  carriage moves where the velocity loop puts it unless the load exceeds the motor's
  current limit. That is an `intvelocity` actuator (the activation integrates the
  commanded velocity into a reference position) with a stiff position gain and
  `forcerange = +-force_limit_n` (the current limit seen at the nut).
- `belt_l<k>`, `belt_r<k>`: the compliant rubber, `N` spring-mounted segments along Y per
  belt (a Winkler foundation), each a capsule whose surface moves at the belt velocity
  (MuJoCo geom `surfacevel`). A segment deflects away from the object by up to
  `max_deflection_mm` (then bottoms on the finger's back plate: a joint limit). Pressing
  the finger further in deflects more segments more: the grasp force rises and the belt
  wraps around a corner (the paper's "enveloping", section V-D).
- `object`: slide X, slide Y, hinge Z at the centroid; one mesh geom per convex piece.

Contacts: only object <-> belt segments (contype/conaffinity), nothing else collides.
"""

from __future__ import annotations

import math

from beltgrip.hand import HandConfig
from beltgrip.sim.objects import ObjectSpec

MM = 1e-3

# ---- physical parameters (estimates, with their reasoning) -------------------------
# Belt compliance. The 1 mm rubber itself is stiff in compression (E A / t for one
# 4.75 x 30 mm patch = 1.8 MPa x 142 mm^2 / 1 mm ~ 260 N/mm), so what deflects by mm is the
# tensioned belt spanning the idlers (Fig. 5), a membrane. Pre-strain of a rubber belt
# stretched over its idlers: ~15 % (ESTIMATE), tension T = E w t eps = 1.8 MPa x 30 mm x
# 1 mm x 0.15 ~ 8 N. A point load mid-span on a membrane of span L = 57 mm has stiffness
# 4 T / L ~ 0.57 N/mm. Each segment gets that stiffness, so a corner pressing one segment
# sees the membrane's point stiffness and a flat face pressing many sees a stiffer belt,
# as a membrane pressed by a plate does. (The Winkler model ignores the coupling of
# neighbouring segments through the tension; that spreads a corner's load in reality.)
BELT_SEGMENT_STIFFNESS_N_M = 570.0
# Effective moving mass per segment: the rubber under it (~0.17 g) plus a share of the
# belt that moves with a membrane mode (~5.5 g belt); 1 g keeps the segment's natural
# frequency (~120 Hz) resolvable at the 1 ms physics step. ESTIMATE.
BELT_SEGMENT_MASS_KG = 1.0e-3
# Rubber is lossy (CR loss factor ~0.1-0.3); a damping ratio of 0.5 on the segment mode
# (c = 2 zeta sqrt(k m)). ESTIMATE.
BELT_SEGMENT_DAMPING_RATIO = 0.5
# Finger velocity loop as seen at the carriage: reaching the current limit takes 0.5 mm of
# position error (stiff, the motor's P/I gains times 288:1 times the screw). ESTIMATE.
FINGER_SERVO_ERROR_AT_LIMIT_MM = 0.5
FINGER_SERVO_DAMPING_RATIO = 1.0
# Inertia reflected to the carriage: rotor and gears (288.4:1) seen through a 4 mm lead,
# J (2 pi / lead)^2, is of the order of tonnes for any plausible rotor inertia, which is
# why the finger cannot be back-driven. Modelled as 1 kg of armature: already 100x the
# heaviest object, so the carriage is rigid against it, while the servo mode (kp / m)
# stays at ~22 Hz, resolvable at the physics step. ESTIMATE (a numerical stand-in).
FINGER_REFLECTED_MASS_KG = 1.0
# Contact: the large compliance is in the belt segments; the contact itself stands for the
# local indentation of the 1 mm rubber by a PLA edge (~0.1-0.3 mm at a few N). MuJoCo
# solref time constant 8 ms (>= 2 physics steps at the 2 ms default; also what keeps the
# step stable), critically damped: measured penetration 0.1-0.3 mm at 1-4 N.
CONTACT_SOLREF = (0.008, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.0005, 0.5, 2.0)
# Soft constraints let a static friction contact creep (~0.2 mm/s for a held square at
# impratio 1, measured). Rubber on PLA under a load far inside its friction cone does not
# creep, so the friction rows are made 30x stiffer than the normal ones (MuJoCo impratio,
# elliptic cones): creep of a held square drops to ~0.005 mm/s.
IMPRATIO = 30
GRAVITY_M_S2 = 9.81


def _prism_vertices(piece: tuple[tuple[float, float], ...], half_t_m: float) -> str:
    vs = []
    for z in (-half_t_m, half_t_m):
        for x, y in piece:
            vs.append(f"{x * MM:.9g} {y * MM:.9g} {z:.9g}")
    return " ".join(vs)


def object_inertia(obj: ObjectSpec, thickness_mm: float) -> tuple[float, list[float]]:
    """Mass (kg) and full inertia (Ixx Iyy Izz Ixy Ixz Iyz, kg m^2) about the centroid of
    a uniform prism of the outline, scaled to the object's mass."""
    m = obj.mass_g * 1e-3
    a = obj.area_mm2 * MM * MM
    ixx_a, iyy_a, ixy_a = obj.polar_moment_mm4()
    k = m / a * MM**4
    t = thickness_mm * MM
    ixx = ixx_a * k + m * t * t / 12
    iyy = iyy_a * k + m * t * t / 12
    izz = (ixx_a + iyy_a) * k
    return m, [ixx, iyy, izz, -ixy_a * k, 0.0, 0.0]


def build_xml(
    hand: HandConfig,
    obj: ObjectSpec,
    *,
    n_seg: int,
    physics_dt_s: float,
    friction_scale: float = 1.0,
) -> tuple[str, dict[str, float]]:
    """MJCF text of the scene, and the derived constants the simulator needs."""
    g = hand.geometry
    f = hand.finger
    rub = hand.belt_rubber
    half_t = g.object_thickness_mm / 2 * MM
    seg_len = g.belt_length_mm / n_seg
    r = g.belt_thickness_mm / 2
    top = g.belt_top_y_mm
    max_def = rub.max_deflection_mm * MM
    k_seg = BELT_SEGMENT_STIFFNESS_N_M
    c_seg = 2 * BELT_SEGMENT_DAMPING_RATIO * math.sqrt(k_seg * BELT_SEGMENT_MASS_KG)
    kp = f.force_limit_n / (FINGER_SERVO_ERROR_AT_LIMIT_MM * MM)
    m_car = f.carriage_mass_g * 1e-3
    kv = 2 * FINGER_SERVO_DAMPING_RATIO * math.sqrt(kp * (m_car + FINGER_REFLECTED_MASS_KG))
    half_w = g.max_width_mm / 2 * MM
    mass, inertia = object_inertia(obj, g.object_thickness_mm)
    mu = obj.friction * friction_scale
    solref = f"{CONTACT_SOLREF[0]} {CONTACT_SOLREF[1]}"
    solimp = " ".join(str(v) for v in CONTACT_SOLIMP)

    def belt(side: str, sgn: int) -> str:
        # sgn = -1 for the left finger (the object is toward +X), +1 for the right
        out = []
        for k in range(n_seg):
            yc = (top - seg_len * (k + 0.5)) * MM
            half = seg_len / 2 * MM
            x_axis = sgn * r * MM  # capsule axis one radius behind the contact surface
            out.append(
                f'<body name="belt_{side}{k}" pos="0 {yc:.9g} 0">'
                f'<joint name="seg_{side}{k}" type="slide" axis="{sgn} 0 0" limited="true" '
                f'range="0 {max_def:.9g}" stiffness="{k_seg}" damping="{c_seg:.6g}" '
                f'armature="{BELT_SEGMENT_MASS_KG - 1e-4}"/>'
                f'<inertial pos="0 0 0" mass="1e-4" diaginertia="1e-9 1e-9 1e-9"/>'
                f'<geom name="bgeom_{side}{k}" type="capsule" '
                f'fromto="{x_axis:.9g} {-half + r * MM:.9g} 0 {x_axis:.9g} {half - r * MM:.9g} 0" '
                f'size="{r * MM:.9g}" contype="1" conaffinity="2" '
                f'friction="0 0 0" surfacevel="0 0 1e-9 0 0 0" rgba="0.1 0.1 0.1 1"/>'
                "</body>"
            )
        return "".join(out)

    pieces = obj.pieces_mm
    assets = "".join(
        f'<mesh name="piece{i}" vertex="{_prism_vertices(p, half_t)}"/>'
        for i, p in enumerate(pieces)
    )
    obj_geoms = "".join(
        f'<geom name="obj{i}" type="mesh" mesh="piece{i}" contype="2" conaffinity="1" '
        f'friction="{mu:.6g} 0.005 0.0001" mass="0" rgba="1 0.5 0 1"/>'
        for i in range(len(pieces))
    )
    fi = " ".join(f"{v:.9g}" for v in inertia)
    xml = f"""<mujoco model="beltgrip">
<compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
<option timestep="{physics_dt_s:.9g}" gravity="0 {-GRAVITY_M_S2} 0" integrator="implicitfast"
        cone="elliptic" impratio="{IMPRATIO}"/>
<default><geom solref="{solref}" solimp="{solimp}" condim="3"/></default>
<asset>{assets}</asset>
<worldbody>
<body name="finger_l" pos="0 0 0">
  <joint name="finger_l" type="slide" axis="1 0 0" range="{-half_w:.9g} 0"
         armature="{FINGER_REFLECTED_MASS_KG}"/>
  <inertial pos="0 0 0" mass="{m_car:.6g}" diaginertia="1e-6 1e-6 1e-6"/>
  {belt("l", -1)}
</body>
<body name="finger_r" pos="0 0 0">
  <joint name="finger_r" type="slide" axis="1 0 0" range="0 {half_w:.9g}"
         armature="{FINGER_REFLECTED_MASS_KG}"/>
  <inertial pos="0 0 0" mass="{m_car:.6g}" diaginertia="1e-6 1e-6 1e-6"/>
  {belt("r", 1)}
</body>
<body name="object" pos="0 0 0">
  <joint name="obj_x" type="slide" axis="1 0 0"/>
  <joint name="obj_y" type="slide" axis="0 1 0"/>
  <joint name="obj_th" type="hinge" axis="0 0 1"/>
  <inertial pos="0 0 0" mass="{mass:.9g}" fullinertia="{fi}"/>
  {obj_geoms}
</body>
</worldbody>
<actuator>
  <intvelocity name="finger_l" joint="finger_l" kp="{kp:.6g}" kv="{kv:.6g}"
      actrange="{-half_w:.9g} 0" forcerange="{-f.force_limit_n} {f.force_limit_n}"/>
  <intvelocity name="finger_r" joint="finger_r" kp="{kp:.6g}" kv="{kv:.6g}"
      actrange="0 {half_w:.9g}" forcerange="{-f.force_limit_n} {f.force_limit_n}"/>
</actuator>
</mujoco>"""
    consts = {"kp": kp, "kv": kv, "seg_len_mm": seg_len, "seg_radius_mm": r}
    return xml, consts
