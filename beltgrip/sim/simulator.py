"""The in-process simulator: MuJoCo physics, motor models, synthetic camera, trial status.

    sim = Simulator(load_hand(), sample("square"), SimParams(), seed=0)
    sim.reset()                       # object grasped at the start pose, seq 0
    while sim.truth().status == "running":
        state = sim.hand_state(); color, depth = sim.render()
        sim.step(controller(state, color))   # HandCommand answering frame sim.seq, or None

Motors are modelled as the XL330s in velocity mode are driven: the commanded velocity is
clipped to the hand file's velocity limit and slewed at its acceleration limit (the
Profile Acceleration), once per control period. The fingers then follow through a stiff
non-back-drivable lead screw up to their force (current) limit (see model.py); the belt
surfaces move at the profiled velocity (the belt motors' torque, ~0.5 N m / 6 mm = 85 N at
the surface, is far above what friction with a 5-15 g object can resist, so they are
kinematic). Physics runs at `physics_dt_s` in `round(control_period / physics_dt)` steps
per frame.

Determinism: the physics has no randomness; `seed` drives the optional start-pose jitter,
the image realism effects and frame drops. Same seed, same commands: the same trajectory,
bit for bit (MuJoCo is deterministic for one build on one machine).
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import mujoco
import numpy as np

from beltgrip.camera_model import nominal_camera_info
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import (
    LR,
    CameraInfo,
    HandCommand,
    HandState,
    Header,
    Image,
    SimTruth,
)
from beltgrip.sim.camera import DEPTH_SCALE_M, Camera
from beltgrip.sim.model import MM, build_xml
from beltgrip.sim.objects import ObjectSpec, find_object
from beltgrip.sim.rules import CONTROL_PERIOD_S, GOAL_TOLERANCE_DEG
from beltgrip.validity import first_applied

COLOR_FRAME_ID = "camera_color"
DEPTH_FRAME_ID = "camera_depth"


class SimParams(msgspec.Struct, forbid_unknown_fields=True):
    """Everything about a trial that is not the hand or the object. All defaulted."""

    control_period_s: float = CONTROL_PERIOD_S  # the paper's loop rate (sim.rules)
    # The belt's discretisation and the physics step, chosen together (issue 17,
    # results/belt-convergence/README.md). The segment's numerical mass grows as the step
    # squared over its length (model.py, belt_segment_mass_kg), so the two set the belt's
    # line density too: 12 segments at 2 ms (the earlier default), 24 at 1 ms and 48 at
    # 0.5 ms are one belt of 5.7 kg/m, resolved ever finer; 24 at 0.5 ms and 48 at
    # 0.25 ms one of 1.4 kg/m (the real belt: ~0.04 kg/m). At 5.7 kg/m the closed loop
    # did not converge: the proposed method turned 5, 4 and 1 of 5 large samples
    # (rectangle, trapezoid, medium L, square, circle) at 12, 24 and 48 segments, the
    # others dropped in a fast passage through their width maximum (methods A and B
    # agreed at 12, 24 and 48 but for the medium L). At 1.4 kg/m 24 and 48 segments turn
    # 5 and 4 of 5 (the proposed method; A and B not rerun there), and the
    # open-loop tipping thresholds differ by 0.05 at 3 mm of squeeze and 0.09 at 4.5 mm:
    # converged to ~10 % of the friction, not better (48 segments at 0.25 ms would cost
    # ~4x more again). Cost: ~6 ms of physics a frame, against 0.7 ms at 12 and 2 ms.
    physics_dt_s: float = 0.0005
    # per belt: 2.4 mm each, round ends 1.2 mm
    belt_segments: int = 24
    depth: bool = False  # also render z16 depth
    # image realism (0 = off)
    noise_sigma: float = 0.0  # additive Gaussian sensor noise, 8-bit levels
    blur_sigma_px: float = 0.0  # Gaussian blur (defocus, motion)
    brightness_drift: float = 0.0  # relative amplitude of the slow brightness drift
    color_drift: float = 0.0  # relative amplitude of the per-channel gain drift
    drop_prob: float = 0.0  # probability that a frame is dropped (frame_dropped())
    # start pose
    init_angle_deg: float = 0.0  # object rotation at the start (CCW from the outline)
    init_offset_mm: tuple[float, float] = (0.0, 0.0)  # centroid offset from the goal
    init_squeeze_mm: float = 1.25  # per finger past contact; the paper's X_m (Table 2)
    init_jitter_deg: float = 0.0  # seeded uniform jitter of the start angle (+-)
    init_jitter_mm: float = 0.0  # seeded uniform jitter of the start centroid (+-)
    settle_s: float = 0.4  # closing the fingers onto the object before frame 0
    friction_scale: float = 1.0  # multiplies the object's friction against the belts
    # trial
    # cumulative rotation for success (sign = direction), reached within
    # GOAL_TOLERANCE_DEG (sim/rules.py; the controller holds inside it: HOLD_TOLERANCE_DEG)
    goal_deg: float = 360.0
    timeout_s: float = 120.0
    # failure to rotate ("stall"): still held, and no net rotation toward the goal beyond
    # stall_deg past the level last reached, for stall_s, whether or not it rattles;
    # "timeout": still making net progress when timeout_s runs out (_update_status)
    stall_deg: float = 2.0
    stall_s: float = 10.0
    drop_no_contact_s: float = 0.5  # drop: not touching both belts for this long

    def __post_init__(self) -> None:
        if not (self.control_period_s > 0 and math.isfinite(self.control_period_s)):
            raise ValueError(f"control_period_s must be > 0, got {self.control_period_s}")
        if not 0 < self.physics_dt_s <= self.control_period_s:
            raise ValueError(
                f"physics_dt_s must be in (0, control_period_s], got {self.physics_dt_s}"
            )
        if self.belt_segments < 2:
            raise ValueError(f"belt_segments must be >= 2, got {self.belt_segments}")
        if not 0 <= self.drop_prob <= 1:
            raise ValueError(f"drop_prob must be in [0, 1], got {self.drop_prob}")
        for name in ("noise_sigma", "blur_sigma_px", "brightness_drift", "color_drift"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if self.friction_scale <= 0:
            raise ValueError(f"friction_scale must be > 0, got {self.friction_scale}")
        if abs(self.goal_deg) <= GOAL_TOLERANCE_DEG or self.timeout_s <= 0:
            raise ValueError(
                f"goal_deg must exceed the goal tolerance ({GOAL_TOLERANCE_DEG} deg) and "
                f"timeout_s must be > 0, got {self.goal_deg} and {self.timeout_s}"
            )


def _slew(v_prev: float, v_cmd: float, v_max: float, a_max: float, dt: float) -> float:
    """The motor's velocity profile: clip to the limit, slew at the acceleration limit."""
    v_cmd = min(v_max, max(-v_max, v_cmd))
    dv = a_max * dt
    return v_prev + min(dv, max(-dv, v_cmd - v_prev))


class Simulator:
    """One object in the belt gripper; see the module docstring."""

    def __init__(
        self,
        hand: HandConfig,
        obj: ObjectSpec,
        params: SimParams | None = None,
        seed: int = 0,
    ) -> None:
        self.hand = hand
        self.obj = obj
        self.params = p = params if params is not None else SimParams()
        self.seed = int(seed)
        self.n_sub = max(1, round(p.control_period_s / p.physics_dt_s))
        dt = p.control_period_s / self.n_sub
        xml, consts = build_xml(
            hand, obj, n_seg=p.belt_segments, physics_dt_s=dt, friction_scale=p.friction_scale
        )
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        if not self.model.flg_surfacevel:
            raise RuntimeError("model compiled without surface velocity (flg_surfacevel)")
        m = self.model
        self._kp = consts["kp"]
        jid = lambda n: m.joint(n).id  # noqa: E731
        self._q_fl = int(m.jnt_qposadr[jid("finger_l")])
        self._q_fr = int(m.jnt_qposadr[jid("finger_r")])
        self._q_ox = int(m.jnt_qposadr[jid("obj_x")])
        self._q_oy = int(m.jnt_qposadr[jid("obj_y")])
        self._q_th = int(m.jnt_qposadr[jid("obj_th")])
        n = p.belt_segments
        self._q_seg_l = np.array([m.jnt_qposadr[jid(f"seg_l{k}")] for k in range(n)])
        self._q_seg_r = np.array([m.jnt_qposadr[jid(f"seg_r{k}")] for k in range(n)])
        self._g_l = np.array([m.geom(f"bgeom_l{k}").id for k in range(n)])
        self._g_r = np.array([m.geom(f"bgeom_r{k}").id for k in range(n)])
        # geom -> side lookup: 1 left belt, 2 right belt, 0 other
        self._side = np.zeros(m.ngeom, np.int8)
        self._side[self._g_l] = 1
        self._side[self._g_r] = 2
        # surfacevel is in the geom's frame: the local vector of world +Y (bodies unrotated)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, m.geom_quat[self._g_l[0]])
        self._surf_dir = mat.reshape(3, 3).T @ np.array([0.0, 1.0, 0.0])
        g = hand.geometry
        self.seg_y_mm = g.belt_top_y_mm - consts["seg_len_mm"] * (np.arange(n) + 0.5)
        self.camera = Camera(
            hand,
            seed=self.seed,
            noise_sigma=p.noise_sigma,
            blur_sigma_px=p.blur_sigma_px,
            brightness_drift=p.brightness_drift,
            color_drift=p.color_drift,
        )
        self._outline = np.asarray(obj.outline_mm, float)
        self._marker = np.asarray(obj.marker_mm, float)
        self._lead_m = hand.finger.lead_mm * MM
        self.reset()

    # ------------------------------------------------------------------ trial
    def reset(self) -> None:
        """Grasp the object at the start pose: centroid at the goal (X 0, Y belt
        mid-height) plus offsets, fingers at contact width plus `init_squeeze_mm` each.

        The squeeze is applied by closing the fingers over `settle_s` while the object is
        held at its start pose (the belts deflect around it); the object is released at
        frame 0, so the first step starts from the grasp, not from interpenetration, and
        anything that happens next (slip, a turn by the grasp force) is the physics.
        """
        p, m, d = self.params, self.model, self.data
        g = self.hand.geometry
        mujoco.mj_resetData(m, d)
        rng = np.random.default_rng([self.seed, 0x5EED])
        jit_a = rng.uniform(-1, 1) * p.init_jitter_deg
        jit_x, jit_y = rng.uniform(-1, 1, 2) * p.init_jitter_mm
        th = math.radians(p.init_angle_deg + jit_a)
        x0 = p.init_offset_mm[0] + jit_x
        y0 = g.belt_mid_y_mm + p.init_offset_mm[1] + jit_y
        c, s = math.cos(th), math.sin(th)
        xs = self._outline[:, 0] * c - self._outline[:, 1] * s + x0
        xl, xr = float(xs.min()), float(xs.max())
        d.qpos[self._q_ox] = x0 * MM
        d.qpos[self._q_oy] = y0 * MM
        d.qpos[self._q_th] = th
        half_w = g.max_width_mm / 2
        fl0 = max(-half_w, xl - 0.05)
        fr0 = min(half_w, xr + 0.05)
        d.qpos[self._q_fl] = fl0 * MM
        d.qpos[self._q_fr] = fr0 * MM
        d.act[0] = fl0 * MM
        d.act[1] = fr0 * MM
        mujoco.mj_forward(m, d)
        pose = d.qpos[[self._q_ox, self._q_oy, self._q_th]].copy()
        obj_dofs = [self._q_ox, self._q_oy, self._q_th]  # slide/hinge: qpos index = dof index
        sq = p.init_squeeze_mm + 0.05
        steps = max(2, round(p.settle_s / m.opt.timestep))
        chunk = 2
        for i in range(0, steps, chunk):
            f = min(1.0, (i + chunk) / (steps * 0.6))
            d.act[0] = (fl0 + sq * f) * MM
            d.act[1] = (fr0 - sq * f) * MM
            mujoco.mj_step(m, d, chunk)
            # the object is held at its start pose while the belts take up the squeeze
            d.qpos[obj_dofs] = pose
            d.qvel[obj_dofs] = 0.0
        mujoco.mj_forward(m, d)
        d.time = 0.0
        self.seq = 0
        self.sub_step = 0  # physics steps done of the current period (advance)
        self._v_f = [0.0, 0.0]  # profiled finger velocities (mm/s)
        self._v_b = [0.0, 0.0]  # profiled belt velocities (mm/s)
        self._belt_pos = [0.0, 0.0]
        self._applied = (0, 0)  # (stamp, first applied) of the newest command (hand_state)
        self._theta0 = self._theta()
        self._status = "running"
        self._detail = ""
        self._no_contact_s = 0.0
        self._anchor_turned = 0.0  # net rotation toward the goal (rad) last counted
        self._anchor_t = 0.0
        self._contacts = self._contact_sides()
        self._update_status()

    @property
    def stamp_ns(self) -> int:
        """Simulated time of the current frame: seq x control period."""
        return int(round(self.seq * self.params.control_period_s * 1e9))

    @property
    def sim_time_s(self) -> float:
        return self.seq * self.params.control_period_s

    def header(self, frame_id: str = "") -> Header:
        return Header(seq=self.seq, stamp_ns=self.stamp_ns, frame_id=frame_id)

    def _theta(self) -> float:
        return float(self.data.qpos[self._q_th]) + self.obj.marker_angle_rad

    def step(self, cmd: HandCommand | None) -> None:
        """Apply `cmd` (None, or one past its deadline: belts stop, fingers hold, as the
        motor bridge does) and advance one control period."""
        if self.sub_step:
            raise RuntimeError(f"step() in the middle of a period (at sub-step {self.sub_step})")
        self._advance(cmd, self.n_sub, self.params.control_period_s)

    def advance(self, cmd: HandCommand | None, n_steps: int) -> bool:
        """Apply `cmd` (as step) for `n_steps` physics steps of the current control period,
        at most to its end; True when that completes the period (the frame is due).

        For a simulator that keeps real time with commands that arrive mid-period (the
        hardware-in-the-loop node): the motors' velocity slew and the belts' surface
        velocity follow the command from where the last part left them, so a period in
        parts moves as one period would under the same command, and a command that changes
        mid-period acts from the part after it arrived, not from the period's start."""
        self._advance(cmd, *self.part(n_steps))
        return self.sub_step == 0

    def part(self, n_steps: int) -> tuple[int, float]:
        """(physics steps, seconds) that `advance(cmd, n_steps)` would take: `n_steps` cut
        at the period's end; a whole period lasts the control period exactly, as in step."""
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        n = min(n_steps, self.n_sub - self.sub_step)
        if n == self.n_sub:
            return n, self.params.control_period_s
        return n, n * self.model.opt.timestep

    def _advance(self, cmd: HandCommand | None, n: int, T: float) -> None:
        """`n` physics steps lasting `T` s under `cmd`; the period's end (seq, contacts,
        the trial's status) when they complete it."""
        m, d = self.model, self.data
        if cmd is not None and cmd.deadline_ns <= self.stamp_ns:
            cmd = None
        if cmd is not None:
            now_ns = self.stamp_ns + int(round(self.sub_step * m.opt.timestep * 1e9))
            self._applied = first_applied(self._applied, cmd, now_ns)
        vf = (0.0, 0.0) if cmd is None else (cmd.finger_vel_mm_s.left, cmd.finger_vel_mm_s.right)
        vb = (0.0, 0.0) if cmd is None else (cmd.belt_vel_mm_s.left, cmd.belt_vel_mm_s.right)
        fh, bh = self.hand.finger, self.hand.belt
        mean_f = [0.0, 0.0]
        for i in range(2):
            new = _slew(self._v_f[i], vf[i], fh.max_vel_mm_s, fh.max_acc_mm_s2, T)
            mean_f[i] = (self._v_f[i] + new) / 2  # exact displacement of the linear ramp
            self._v_f[i] = new
            newb = _slew(self._v_b[i], vb[i], bh.max_vel_mm_s, bh.max_acc_mm_s2, T)
            mean_b = (self._v_b[i] + newb) / 2
            self._v_b[i] = newb
            self._belt_pos[i] += mean_b * T
            geoms = self._g_l if i == 0 else self._g_r
            m.geom_surfacevel[geoms, :3] = self._surf_dir * (mean_b * MM)
        d.ctrl[0] = mean_f[0] * MM
        d.ctrl[1] = mean_f[1] * MM
        mujoco.mj_step(m, d, n)
        # anti-windup: at the current limit the velocity loop's reference cannot run away
        # from the carriage (it would snap the finger when the load goes)
        lim = self.hand.finger.force_limit_n / self._kp
        for a, q in ((0, self._q_fl), (1, self._q_fr)):
            d.act[a] = min(d.qpos[q] + lim, max(d.qpos[q] - lim, d.act[a]))
        self.sub_step = (self.sub_step + n) % self.n_sub
        if self.sub_step:
            return
        self.seq += 1
        self._contacts = self._contact_sides()
        self._update_status()

    def _contact_sides(self) -> tuple[bool, bool]:
        d = self.data
        if d.ncon == 0:
            return False, False
        sides = self._side[d.contact.geom[: d.ncon]]
        touching = sides.max(axis=1)
        return bool((touching == 1).any()), bool((touching == 2).any())

    def _update_status(self) -> None:
        if self._status != "running":
            return
        p, d = self.params, self.data
        t = self.sim_time_s
        if not np.isfinite(d.qpos).all():
            self._status, self._detail = "drop", "physics diverged (non-finite state)"
            return
        theta = self._theta()
        y = d.qpos[self._q_oy] / MM
        g = self.hand.geometry
        bottom = g.belt_top_y_mm - g.belt_length_mm
        held = self._contacts[0] and self._contacts[1]
        self._no_contact_s = 0.0 if held else self._no_contact_s + p.control_period_s
        turned = (theta - self._theta0) * math.copysign(1.0, p.goal_deg)
        if turned >= math.radians(abs(p.goal_deg) - GOAL_TOLERANCE_DEG):
            self._status, self._detail = "success", f"turned {math.degrees(turned):.1f} deg"
        elif y < bottom:
            self._status, self._detail = "drop", f"centroid Y {y:.1f} mm below the belts"
        elif self._no_contact_s >= p.drop_no_contact_s:
            self._status = "drop"
            self._detail = f"not touching both belts for {self._no_contact_s:.2f} s"
        else:
            # Net progress: the rotation toward the goal must get stall_deg beyond the
            # level it last reached (a ratchet). Rattling back and forth, losing a belt
            # for a frame or turning backwards never counts: the rule used to re-anchor on
            # any |change| > stall_deg and whenever a belt lost contact, so a rattling
            # object (issue 17's trace: the large rectangle at ~119 deg/s rms around 94
            # deg) never stalled and ran to the time limit as a "timeout".
            if turned > self._anchor_turned + math.radians(p.stall_deg):
                self._anchor_turned, self._anchor_t = turned, t
            # declared only while held: an object off a belt is on its way to a drop
            # (drop_no_contact_s) or back into the grasp, and the next frames say which
            if held and t - self._anchor_t >= p.stall_s:
                self._status = "stall"
                self._detail = (
                    f"no net rotation beyond {p.stall_deg} deg in {p.stall_s} s while held"
                    f" (stuck at {math.degrees(self._anchor_turned):.1f} deg)"
                )
            elif t >= p.timeout_s:
                self._status = "timeout"
                self._detail = f"{t:.1f} s, still turning ({math.degrees(turned):.1f} deg)"

    # ------------------------------------------------------------------ outputs
    def object_pose_mm(self) -> tuple[float, float, float]:
        """True centroid X, Y (mm) and body rotation from the outline (rad, cumulative)."""
        q = self.data.qpos
        return q[self._q_ox] / MM, q[self._q_oy] / MM, float(q[self._q_th])

    def finger_pos_mm(self) -> tuple[float, float]:
        q = self.data.qpos
        return q[self._q_fl] / MM, q[self._q_fr] / MM

    def belt_deflection_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Deflection of each belt segment (mm, >= 0 away from the object), top to bottom."""
        q = self.data.qpos
        return q[self._q_seg_l] / MM, q[self._q_seg_r] / MM

    def grasp_force_n(self) -> tuple[float, float]:
        """Force each finger's servo exerts on its carriage (N, + toward +X)."""
        f = self.data.actuator_force
        return float(f[0]), float(f[1])

    def belt_load_n(self) -> tuple[float, float]:
        """Force the object exerts on each belt along the belt (N, + toward +Y), summed over
        that belt's contacts: what the belt motor drives against. From the constraint
        forces of the last step, in each contact's frame (elliptic cones: normal, then the
        two tangents), turned into the world frame."""
        d = self.data
        if d.ncon == 0:
            return 0.0, 0.0
        con = d.contact
        sides = self._side[con.geom]  # (ncon, 2): 0 object, 1 left belt, 2 right belt
        side = sides.max(axis=1)
        adr = con.efc_address
        use = (side > 0) & (adr >= 0)
        if not use.any():
            return 0.0, 0.0
        # elliptic cones: rows normal, tangent 1, tangent 2 (then torsion, not wanted)
        n = np.minimum(con.dim[use], 3)
        rows = adr[use, None] + np.arange(3)
        valid = np.arange(3) < n[:, None]
        f = np.where(valid, d.efc_force[np.where(valid, rows, 0)], 0.0)
        frame_y = con.frame[use].reshape(-1, 3, 3)[:, :, 1]  # world Y of each frame row
        fy = (f * frame_y).sum(axis=1)
        # the contact force acts on geom 2 (the normal points from geom 1 to geom 2);
        # when geom 2 is the object, the belt bears the reaction
        fy = np.where(sides[use, 1] == 0, -fy, fy)
        s_use = side[use]
        return float(fy[s_use == 1].sum()), float(fy[s_use == 2].sum())

    def hand_state(self) -> HandState:
        d = self.data
        fl, fr = self.finger_pos_mm()
        # motor current from the servo force: torque = F lead / (2 pi eta), I = torque / kt
        fh, mo = self.hand.finger, self.hand.motor
        k_i = self._lead_m / (2 * math.pi * fh.screw_efficiency) / mo.torque_constant_nm_per_a
        cur_f = [abs(float(d.actuator_force[a])) * k_i * 1000 for a in (0, 1)]
        # belt motor current from the load along the belt: torque = F r, I = torque / kt
        # (the belt's own friction on its idlers is not modelled: 0 with no object)
        k_b = self.hand.belt.drive_radius_mm * MM / mo.torque_constant_nm_per_a
        cur_b = [abs(f) * k_b * 1000 for f in self.belt_load_n()]
        return HandState(
            header=self.header("hand"),
            finger_pos_mm=_lr(fl, fr),
            finger_vel_mm_s=_lr(d.qvel[self._q_fl] / MM, d.qvel[self._q_fr] / MM),
            belt_pos_mm=_lr(*self._belt_pos),
            belt_vel_mm_s=_lr(*self._v_b),
            current_ma=[cur_f[0], cur_f[1], cur_b[0], cur_b[1]],
            hw_error=[0, 0, 0, 0],
            torque_enabled=True,
            command_stamp_ns=self._applied[0],
            command_applied_ns=self._applied[1],
        )

    def camera_info(self) -> CameraInfo:
        return nominal_camera_info(self.hand, self.header(COLOR_FRAME_ID), DEPTH_SCALE_M)

    def render_arrays(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The current frame as arrays (internal buffers: copy to keep)."""
        x, y, th = self.object_pose_mm()
        c, s = math.cos(th), math.sin(th)
        o = self._outline
        world = np.empty_like(o)
        world[:, 0] = o[:, 0] * c - o[:, 1] * s + x
        world[:, 1] = o[:, 0] * s + o[:, 1] * c + y
        mx, my = self._marker
        marker = (mx * c - my * s + x, mx * s + my * c + y)
        return self.camera.render(
            world,
            marker,
            self.finger_pos_mm(),
            self.belt_deflection_mm(),
            self.seg_y_mm,
            self.obj.color_bgr,
            self.seq,
            self.sim_time_s,
            self.params.depth,
        )

    def render(self) -> tuple[Image, Image | None]:
        """Colour bgr8 (and z16 depth if params.depth) of the current frame."""
        img, dep = self.render_arrays()
        w, h = self.camera.w, self.camera.h
        color = Image(self.header(COLOR_FRAME_ID), w, h, "bgr8", w * 3, img.tobytes())
        depth = None
        if dep is not None:
            depth = Image(self.header(DEPTH_FRAME_ID), w, h, "z16", w * 2, dep.tobytes())
        return color, depth

    def frame_dropped(self) -> bool:
        """Whether the current frame is lost (seeded by seed and seq, so reproducible)."""
        pr = self.params.drop_prob
        if pr <= 0:
            return False
        return bool(np.random.default_rng([self.seed, self.seq, 0xD40]).random() < pr)

    def truth(self) -> SimTruth:
        x, y, _ = self.object_pose_mm()
        return SimTruth(
            header=self.header("hand"),
            x_mm=float(x),
            y_mm=float(y),
            theta_rad=self._theta(),
            status=self._status,  # type: ignore[arg-type]
            contact_left=self._contacts[0],
            contact_right=self._contacts[1],
            sim_time_s=self.sim_time_s,
            object_name=f"{self.obj.name}/{self.obj.size}",
            detail=self._detail,
        )

    @property
    def status(self) -> str:
        return self._status


def _lr(a: float, b: float) -> LR:
    return LR(float(a), float(b))


def simulator_for(
    hand: HandConfig, params: object, pipeline_dir: Path, sim_params: SimParams | None = None
) -> Simulator:
    """The Simulator a sim-type node's params describe (`object`, `size`, `shapes_file`
    relative to the pipeline's folder, `seed`, `sim`), as the sim and hil_sim nodes and
    the in-process evaluation all build it; `sim_params` replaces `params.sim`."""
    shapes = str(pipeline_dir / params.shapes_file) if params.shapes_file else None  # type: ignore[attr-defined]
    obj = find_object(params.object, params.size, shapes)  # type: ignore[attr-defined]
    return Simulator(hand, obj, sim_params or params.sim, params.seed)  # type: ignore[attr-defined]
