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
- `belt_l<k>`, `belt_r<k>`: the compliant rubber, `N` segments along Y per belt, each a
  capsule whose surface moves at the belt velocity (MuJoCo geom `surfacevel`), on a slide
  joint along X and a hinge about Z that keeps it along the belt's local direction (an
  equality on a fixed tendon; see BELT_SLOPE_SOLREF). The segments are coupled as a
  tensioned string (fixed tendons between neighbours, the ends held by the idlers; see
  BELT_TENSION_N), so a corner deflects a smooth dent, not one step. A segment deflects
  away from the object by up to `max_deflection_mm` (then bottoms on the finger's frame:
  a hard joint limit). Pressing the finger further in deflects more of the belt: the
  grasp force rises and the belt wraps around a corner (the paper's "enveloping", section V-D).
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
# tensioned belt spanning the idlers (Fig. 5), a string under tension. Pre-strain of a
# rubber belt stretched over its idlers: ~15 % (ESTIMATE), tension
# T = E w t eps = 1.8 MPa x 30 mm x 1 mm x 0.15 ~ 8 N.
BELT_TENSION_N = 8.0
# The belt is discretised into N segments along Y, each a slide joint along X, coupled to
# its neighbours by the string's tension: the transverse force on segment i is
# T/h (2 d_i - d_(i-1) - d_(i+1)) (central difference of T d''(y), h = segment length),
# with the ends held at d = 0 by the idlers half a segment beyond the end segments
# (stiffness 2 T / h to ground). A point load then sees the string's own stiffness,
# T L / (a (L - a)) at distance a from an idler (4 T / L ~ 0.56 N/mm at mid-span), and the
# deflection spreads to the neighbouring segments as a real belt's does. Without the
# coupling (independent springs, a Winkler bed) a corner carried along the belt meets the
# undeflected next segment as a step of the full deflection (mm): it snags and is thrown
# off, an artefact that dropped squares at ~20 deg in closed loop.
# Behind the belt there is air (hand.toml, belt_rubber): no foundation stiffness.
# Effective moving mass per segment. The rubber under a segment is ~0.2 g, but the
# coupled chain's highest mode has stiffness ~4 T / h, and explicit springs are stable
# only for omega dt < 2; the mass is the smallest that keeps omega_max dt = 1 at the
# physics step (a numerical stand-in, like the finger's armature). It scales as
# dt^2 / h, so a finer belt needs a proportionally shorter step to stay the same belt:
# at 24 segments and 0.5 ms (the default, simulator.py) it is ~3.4 g per segment, 1.4
# kg/m of belt (12 segments at 2 ms, the earlier default, made 5.7 kg/m; the real belt
# is ~0.04 kg/m), whose slowest mode (~20 Hz) is far faster than a contact moves along
# the belt, so the belt is quasi-static, as the real one is. The lighter the better:
# at 5.7 kg/m the closed loop did not converge in the segment count (simulator.py), and
# at 22.7 kg/m (96 segments at 0.5 ms) and 91 kg/m (48 at 2 ms) the grasp did not even
# settle within SimParams.settle_s (the finger at its force cap, the belt short of it).
BELT_MIN_SEGMENT_MASS_KG = 1.0e-3
BELT_OMEGA_DT = 1.0
# Collision shape of a segment: a capsule whose flat side is the belt surface. Neighbouring
# segments at different deflections form a staircase (step = the dent's slope x h; a
# corner pressing ~2 N into the 8 N belt bends it by ~F/T = 0.25 rad, i.e. ~0.6 mm steps
# at h = 4.75 mm) where the real belt is smooth. A corner carried along the belt has to
# ride over each step on the next capsule's rounded end; with friction mu the contact
# jams once the step exceeds ~(1 - cos(atan(1/mu))) r (~0.33 r at mu = 0.9). With the
# belt's own half thickness as the radius (0.5 mm) every step jams or snags a corner and
# the gaps between capsule ends are 0.5 mm notches. So the rounding radius is half a
# segment (the cylinders overlap their neighbours by it: no notches), and the ramp it
# gives carries a corner over steps up to ~0.8 mm. A numerical device for the smooth
# belt, not a property of the rubber.
# That staircase does not go away with more segments: the step is slope x h and the
# rounding h / 2, so every step is a ramp of the same angle whatever the count, and a
# finer belt has more of them under a corner. Measured (issue 17, results/
# belt-convergence/README.md): a square pinched 4 deg from flat with mu = 0.72, where Coulomb
# statics says it slips to flat (tan 41 deg = 0.87 > mu), slipped 4.1 and 4.5 deg at 12
# and 24 segments, but locked (0.05 deg) at 48 and slipped 1.1 at 96. So each segment
# also tilts (a hinge about Z) to lie along the belt's local direction, the chord from its
# neighbour above to the one below (`BELT_SLOPE_SOLREF` below): the capsules then form a
# polyline along the dent, as the real belt's smooth curve, and the same square slips
# 4.0-4.6 deg at 12, 24 and 48 segments. The belt's surface velocity is along each
# capsule's own axis, so along the tilted belt.
# The tilt follows the neighbours' deflections through an equality constraint, as stiff
# as the bottoming stop: a geometric condition, not an elastic one (the belt's bending
# stiffness, ~E t^3 / 12 per width = 0.15 N mm, is negligible against its tension). The
# equality is linear (a fixed tendon), so it sets the tilt ANGLE to the chord's slope:
# the capsule's slope is tan(slope), 3 % steep at a slope of 0.3, 16 % at 0.63 (steep
# dents: next to an idler under the deepest squeeze). The string model's tension term is
# a small-slope approximation as well. (BELT_SLOPE_SOLREF, below: the stop's.)
BELT_SEGMENT_ROUNDING = 0.5
# Rubber is lossy (CR loss factor ~0.1-0.3); a damping ratio of 0.5 on the segment mode
# (c = 2 zeta sqrt(k m)). ESTIMATE.
BELT_SEGMENT_DAMPING_RATIO = 0.5
# Where the belt bottoms on the finger (hand.toml, belt_rubber.max_deflection_mm) the
# rubber meets the finger's rigid frame: a hard stop, not MuJoCo's default soft joint
# limit (time constant 20 ms), under which a segment pressed by the 10 N grasp-force cap
# went 0.9 mm past a 3 mm limit. A stop twice as stiff as the object contact (time
# constant 4 ms, >= 2 physics steps up to a 2 ms step, 8 at the default 0.5 ms; the
# contact's impedance): at the
# force cap a segment stays 0.04 mm past the limit (tests/test_sim_physics.py allows 0.2).
BELT_LIMIT_SOLREF = (0.004, 1.0)
BELT_LIMIT_SOLIMP = (0.95, 0.99, 0.0005, 0.5, 2.0)
BELT_SLOPE_SOLREF = BELT_LIMIT_SOLREF


def belt_segment_mass_kg(seg_len_mm: float, physics_dt_s: float) -> float:
    """The segment mass that keeps the coupled belt's highest mode at omega dt =
    BELT_OMEGA_DT (see BELT_TENSION_N)."""
    k_max = 4.0 * BELT_TENSION_N / (seg_len_mm * MM)
    return max(BELT_MIN_SEGMENT_MASS_KG, k_max * (physics_dt_s / BELT_OMEGA_DT) ** 2)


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
# solref time constant 8 ms (>= 2 physics steps up to a 4 ms step; what kept the 2 ms
# step stable), critically damped: measured penetration 0.1-0.3 mm at 1-4 N.
CONTACT_SOLREF = (0.008, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.0005, 0.5, 2.0)
# Soft constraints let a static friction contact creep (~0.2 mm/s for a held square at
# impratio 1, measured). Rubber on PLA under a load far inside its friction cone does not
# creep, so the friction rows are made 30x stiffer than the normal ones (MuJoCo impratio,
# elliptic cones): creep of a held square drops to ~0.005 mm/s.
IMPRATIO = 30
# That is not enough where the tangential load is a large part of the cone. A square
# turned alpha from flat and pinched at opposite corners needs F / N = tan(phi) of its
# friction to hold, phi = 45 deg - alpha the angle of the line between the contacts
# (plus mg / 2N on the belt that carries more of the weight, ~0.06 here; the belt's wrap
# round the corner gives some back). At 15 deg (tan phi = 0.58 against mu 0.9: Coulomb
# friction holds it) the square still crept round at ~0.5 deg/s, at 1.0 deg/s with the
# lighter belt segments of a 0.5 ms step (the soft constraint's regularisation scales
# with the inverse effective mass), and at mu 1.08, where no angle can slip, as well.
# MuJoCo's noslip pass (a projected Gauss-Seidel sweep over the friction rows after the
# main solve, without the soft model's regularisation) removes that creep: the held
# square then turns < 0.03 deg in 3 s at steps of 1, 2 and 4 ms (each with its own
# segment mass), and at mu 1.08 no angle turns, while a square at 2 deg (tan phi = 0.93
# > mu 0.9: friction cannot hold it) still slips to flat, as Coulomb statics says. In
# that test 3 and 10 iterations agree to 1e-3 deg; 5 leaves room. Measured 2026-12-16:
# 15-25 % more physics time per frame.
NOSLIP_ITERATIONS = 5
GRAVITY_M_S2 = 9.81
# Sparse constraint Jacobians. With the belts' tilt joints the model has 5 + 4 N degrees
# of freedom (101 at 24 segments), where MuJoCo itself picks sparse (above 60); measured
# 2026-12-18 at 24 segments and 1 ms, belts turning a square: 2.9 ms of physics a frame
# sparse, 3.6 ms dense (at 12 segments without the tilt joints, 29 DOF, dense had been
# 10-13 % faster).
JACOBIAN = "sparse"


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


def object_friction(hand: HandConfig, obj: ObjectSpec) -> float:
    """The belts' friction on `obj`: its own where it gives one, else the hand file's
    belt_rubber.friction_on_pla (the ESTIMATE for rubber on PLA, the samples' material),
    the one place that value lives."""
    return hand.belt_rubber.friction_on_pla if obj.friction is None else obj.friction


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
    rc = seg_len * BELT_SEGMENT_ROUNDING
    top = g.belt_top_y_mm
    max_def = rub.max_deflection_mm * MM
    h_m = seg_len * MM
    k_cpl = BELT_TENSION_N / h_m  # neighbour coupling, N/m
    k_end = 2 * BELT_TENSION_N / h_m  # end segment to its idler
    m_seg = belt_segment_mass_kg(seg_len, physics_dt_s)
    c_seg = 2 * BELT_SEGMENT_DAMPING_RATIO * math.sqrt(k_cpl * m_seg)
    kp = f.force_limit_n / (FINGER_SERVO_ERROR_AT_LIMIT_MM * MM)
    m_car = f.carriage_mass_g * 1e-3
    kv = 2 * FINGER_SERVO_DAMPING_RATIO * math.sqrt(kp * (m_car + FINGER_REFLECTED_MASS_KG))
    half_w = g.max_width_mm / 2 * MM
    mass, inertia = object_inertia(obj, g.object_thickness_mm)
    mu = object_friction(hand, obj) * friction_scale
    solref = f"{CONTACT_SOLREF[0]} {CONTACT_SOLREF[1]}"
    solimp = " ".join(str(v) for v in CONTACT_SOLIMP)
    limit_solref = f"{BELT_LIMIT_SOLREF[0]} {BELT_LIMIT_SOLREF[1]}"
    limit_solimp = " ".join(str(v) for v in BELT_LIMIT_SOLIMP)
    slope_solref = f"{BELT_SLOPE_SOLREF[0]} {BELT_SLOPE_SOLREF[1]}"

    def belt(side: str, sgn: int) -> str:
        # sgn = -1 for the left finger (the object is toward +X), +1 for the right
        out = []
        for k in range(n_seg):
            yc = (top - seg_len * (k + 0.5)) * MM
            half = seg_len / 2 * MM
            x_axis = sgn * rc * MM  # capsule axis one radius behind the contact surface
            # The cylinder spans the whole segment (its rounded ends overlap the
            # neighbours), except at the belt's ends, where the belt leaves over its idler.
            y_top = (half - rc * MM) if k == 0 else half
            y_bot = (-half + rc * MM) if k == n_seg - 1 else -half
            k_seg = k_end if k in (0, n_seg - 1) else 0.0
            out.append(
                f'<body name="belt_{side}{k}" pos="0 {yc:.9g} 0">'
                f'<joint name="seg_{side}{k}" type="slide" axis="{sgn} 0 0" limited="true" '
                f'range="0 {max_def:.9g}" solreflimit="{limit_solref}" '
                f'solimplimit="{limit_solimp}" stiffness="{k_seg:.6g}" damping="{c_seg:.6g}" '
                f'armature="{m_seg - 1e-4:.6g}"/>'
                f'<joint name="tilt_{side}{k}" type="hinge" axis="0 0 1" '
                f'armature="{m_seg * h_m * h_m / 12:.6g}"/>'
                f'<inertial pos="0 0 0" mass="1e-4" diaginertia="1e-9 1e-9 1e-9"/>'
                f'<geom name="bgeom_{side}{k}" type="capsule" '
                f'fromto="{x_axis:.9g} {y_bot:.9g} 0 {x_axis:.9g} {y_top:.9g} 0" '
                f'size="{rc * MM:.9g}" contype="1" conaffinity="2" '
                f'friction="0 0 0" surfacevel="0 0 1e-9 0 0 0" rgba="0.1 0.1 0.1 1"/>'
                "</body>"
            )
        return "".join(out)

    def couplings(side: str) -> str:
        # the string's tension between neighbouring segments: a spring on d_k - d_(k+1)
        return "".join(
            f'<fixed name="tension_{side}{k}" stiffness="{k_cpl:.6g}" springlength="0" '
            f'damping="{c_seg:.6g}">'
            f'<joint joint="seg_{side}{k}" coef="1"/><joint joint="seg_{side}{k + 1}" coef="-1"/>'
            "</fixed>"
            for k in range(n_seg - 1)
        )

    def slopes(side: str, sgn: int) -> str:
        # tilt_k = -sgn (d_up - d_down) / dy: each capsule lies along the belt's local
        # direction, from the neighbour above to the one below (an idler, d = 0, half a
        # segment beyond the end ones), so the segments form a polyline, not a staircase
        out = []
        for k in range(n_seg):
            terms = [f'<joint joint="tilt_{side}{k}" coef="1"/>']
            up, down = k - 1, k + 1
            dy = (1.5 if k in (0, n_seg - 1) else 2.0) * h_m
            if up >= 0:
                terms.append(f'<joint joint="seg_{side}{up}" coef="{sgn / dy:.9g}"/>')
            if down < n_seg:
                terms.append(f'<joint joint="seg_{side}{down}" coef="{-sgn / dy:.9g}"/>')
            out.append(f'<fixed name="slope_{side}{k}">{"".join(terms)}</fixed>')
        return "".join(out)

    def slope_equalities(side: str) -> str:
        return "".join(
            f'<tendon tendon1="slope_{side}{k}" solref="{slope_solref}" solimp="{limit_solimp}"/>'
            for k in range(n_seg)
        )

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
        jacobian="{JACOBIAN}" cone="elliptic" impratio="{IMPRATIO}"
        noslip_iterations="{NOSLIP_ITERATIONS}"/>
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
<tendon>{couplings("l")}{couplings("r")}{slopes("l", -1)}{slopes("r", 1)}</tendon>
<equality>{slope_equalities("l")}{slope_equalities("r")}</equality>
<actuator>
  <intvelocity name="finger_l" joint="finger_l" kp="{kp:.6g}" kv="{kv:.6g}"
      actrange="{-half_w:.9g} 0" forcerange="{-f.force_limit_n} {f.force_limit_n}"/>
  <intvelocity name="finger_r" joint="finger_r" kp="{kp:.6g}" kv="{kv:.6g}"
      actrange="0 {half_w:.9g}" forcerange="{-f.force_limit_n} {f.force_limit_n}"/>
</actuator>
</mujoco>"""
    consts = {
        "kp": kp,
        "kv": kv,
        "seg_len_mm": seg_len,
        "seg_radius_mm": rc,
        "seg_mass_kg": m_seg,
    }
    return xml, consts
