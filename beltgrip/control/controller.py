"""The per-frame controller: ObjectObservation + HandState -> HandCommand + ControllerState.

Implements the paper's Proposed method (eqs. (1)-(11)), Method A (eq. (12)) and Method B
(eqs. (13)-(14)) on top of the pure functions in `equations`. No Zenoh, no wall clock:
the time step is the difference of consecutive observation stamps, so replaying a
recording reproduces the commands exactly.

Time step. dt(t) = stamp(t) - stamp(t-1) of the observations. "By the next frame" is read
as "over the next dt, assuming the next frame comes one present period later", so eq. (1)
budgets, the eq. (7)/(11) displacements and their division into velocities all use the
present dt. The first frame after construction, `reset()`, a hold or a gap (dt <= 0 or dt
longer than `observation_timeout_s`) uses `nominal_period_s` and does no eq. (10)
cancellation, because there is no valid previous frame to compare with.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Literal

import msgspec
import numpy as np

from beltgrip.control import equations as eq
from beltgrip.control.workspace import goal_problem
from beltgrip.hand import HandConfig
from beltgrip.perception.contacts import ContactError, Contacts
from beltgrip.schemas.messages import (
    LR,
    ControllerState,
    Goal,
    HandCommand,
    HandState,
    Header,
    ObjectObservation,
)
from beltgrip.sim.rules import CONTROL_PERIOD_S, GOAL_TOLERANCE_DEG  # the trial's rules

Method = Literal["proposed", "A", "B"]

HOLD_TOLERANCE_DEG = GOAL_TOLERANCE_DEG / 2
"""The controller stops and holds once its estimate of the remaining rotation is within
this: inside GOAL_TOLERANCE_DEG by a margin for the estimate's own error (perception's
orientation error against ground truth: mean 0.09 deg, at most 0.95 deg over the
samples; README, Perception). The margin covers the mean error 5x over, not the worst
case: a hold at 0.5 deg with the small star's 0.95 deg error can still end short.
With the two equal, the controller stopped at the first frame its estimate entered the
band, so the true angle sat at the band's edge, on either side of it by the estimate's
error: with Coulomb friction that holds (the simulator's noslip pass), 2 of 96 trials
(`beltgrip eval --quick`, 2026-12-16, results/quick-noslip-hold-1deg/) stopped at 358.93
and 358.97 deg and were judged stalls; with this band both succeed."""


class ControllerParams(msgspec.Struct, forbid_unknown_fields=True):
    """The controller's parameters (`[nodes.<name>.params]` of a pipeline file).

    Gains, goals and delta_w default to the paper's Table 2; X_m and the Method B belt
    rate to section VI-B.
    """

    method: Method = "proposed"
    K_theta: float = 0.3
    K_f_pos: float = 0.5
    K_b_pos: float = 0.1
    X_goal_mm: float = 0.0
    Y_goal_mm: float = -41.0
    theta_goal_deg: float = 360.0
    delta_w_mm: float = 4.7
    X_m_mm: float = 1.25
    method_b_belt_mm_s: float = 3.3
    # Paper VII-A: "fix Delta theta_goal in (2) to a large value" to rotate until stopped.
    continuous: bool = False
    continuous_dtheta_goal_deg: float = 360.0
    direction: Literal["ccw", "cw"] = "ccw"
    # theta_goal counts from the orientation at the first observation after start,
    # reset() or a new goal ("start": the paper's "rotate to 1 revolution"), or is compared
    # with the perception's cumulative theta as is ("absolute").
    theta_reference: Literal["start", "absolute"] = "start"
    nominal_period_s: float = CONTROL_PERIOD_S  # the paper's loop rate; first frame only
    observation_timeout_s: float = 0.25  # ~10 frames at the paper's loop rate
    # deadline = stamp + this; 0 means the hand's motors.command_timeout_ms.
    command_validity_s: float = 0.0
    # Below this rotational radius the contact pair is degenerate (a point, a failed
    # segmentation): hold rather than divide by ~0.
    min_radius_mm: float = 1.0
    # Clamp the eq. (5) deflection to the belt's travel (belt_rubber.max_deflection_mm):
    # pressing further would push the finger's rigid back plate into the object.
    clamp_deflection: bool = True
    # The time from a frame's exposure to its command acting on the motors (s; ESTIMATE
    # per rig, see `Controller._at_action`). 0: the command acts at the frame's instant,
    # which is the lock-step simulator's loop and the paper's eq. (3) as written.
    # "measured": the median of the last DELAY_SAMPLES delays the hand states report
    # (HandState.command_applied_ns - command_stamp_ns; 0 until the first), which needs
    # the frames and the motors on one clock (the robot's; the bridge's check_deadline).
    # Method B predicts nothing and ignores it.
    actuation_delay_s: float | Literal["measured"] = 0.0

    def __post_init__(self) -> None:
        for name in (
            "K_theta", "K_f_pos", "K_b_pos", "X_goal_mm", "Y_goal_mm", "theta_goal_deg",
            "delta_w_mm", "X_m_mm", "method_b_belt_mm_s", "continuous_dtheta_goal_deg",
            "nominal_period_s", "observation_timeout_s",
            "command_validity_s", "min_radius_mm",
        ):  # fmt: skip
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"controller param {name} must be finite, got {v}")
        for name in ("K_theta", "K_f_pos", "K_b_pos", "delta_w_mm", "X_m_mm"):
            if getattr(self, name) < 0:
                raise ValueError(f"controller param {name} must be >= 0")
        if self.nominal_period_s <= 0 or self.observation_timeout_s <= 0:
            raise ValueError("nominal_period_s and observation_timeout_s must be > 0")
        d = self.actuation_delay_s
        if isinstance(d, str):
            if d != "measured":
                raise ValueError(
                    f'controller param actuation_delay_s must be seconds or "measured", got {d!r}'
                )
        elif not (math.isfinite(d) and d >= 0):
            raise ValueError(
                f'controller param actuation_delay_s must be >= 0 s or "measured", got {d}'
            )
        elif d > self.observation_timeout_s:
            raise ValueError(
                f"controller param actuation_delay_s={self.actuation_delay_s} is longer than "
                f"observation_timeout_s={self.observation_timeout_s}: a command that late "
                "answers a frame the controller would already call stale"
            )
        s = 1 if self.direction == "ccw" else -1
        if not self.continuous and s * self.theta_goal_deg < 0:
            raise ValueError(
                f"theta_goal_deg={self.theta_goal_deg} points against direction="
                f"{self.direction!r}: use a positive goal for ccw, a negative one for cw"
            )


@dataclass
class _Prev:
    """What the last planned frame left, for eq. (10)."""

    stamp_ns: int
    theta_rad: float
    belt_l_mm: float
    belt_r_mm: float


def _at_stamp(pos: LR, vel: LR, state: HandState, stamp_ns: int) -> tuple[float, float]:
    """`pos` (left, right, mm) of `state` carried to `stamp_ns` at its velocity `vel`:
    pos + vel (t - t_state). First order, exact at constant speed; unchanged when the
    stamps agree or the velocity is not finite."""
    h_s = (stamp_ns - state.header.stamp_ns) * 1e-9
    if h_s == 0.0 or not vel.finite():
        return pos.left, pos.right
    return pos.left + vel.left * h_s, pos.right + vel.right * h_s


def _belts_at(state: HandState, frame: Header) -> tuple[float, float]:
    """The belt positions (left, right, mm) when `frame` was taken, from a hand state
    stamped at another time: b - v (t_state - t_frame).

    Eqs. (9)-(10) compare the belts' displacement with the object's rotation between two
    frames, so both must span the same interval. The newest hand state, which the rest
    of the plan uses, can be one or several frames newer than the frame on a live bus,
    by a different amount for consecutive frames: two frames planned with the same state
    saw the object turn while the belts "did not move", and eq. (10) then reversed the
    belts to cancel a rotation by "others" that was the belts' own (seen in the
    real-time fault test). So the controller node also passes the first state at or
    after the frame's stamp (the frame's own in the simulator; within one motor cycle,
    10 ms, on the robot), and this brings it back to the stamp: first order in its own
    belt velocity, exact at constant speed, off by a t^2 / 2 (<= 0.08 mm at the belts'
    1600 mm/s^2 over 10 ms) while they accelerate. In lock-step the state is the frame's
    own: no correction, the same numbers as before."""
    return _at_stamp(state.belt_pos_mm, state.belt_vel_mm_s, state, frame.stamp_ns)


DELAY_SAMPLES = 9
"""How many of the newest commands' delays `actuation_delay_s = "measured"` takes the
median of: a command caught behind a slow frame or a bridge cycle does not move it, and
a change of the loop's delay shows within ~0.2 s at the paper's rate."""


class StateHistory:
    """The last `size` hand states, to find each frame's own for eqs. (9)-(10) (see
    `_belts_at`): the controller node keeps one, and the replay regression keeps one the
    same way."""

    def __init__(self, size: int) -> None:
        self._states: deque[HandState] = deque(maxlen=max(1, size))

    def add(self, state: HandState) -> None:
        if self._states and state.header.stamp_ns < self._states[-1].header.stamp_ns:
            self._states.clear()  # the source restarted: its old stamps mean nothing
        self._states.append(state)

    def at_frame(self, frame: Header) -> HandState | None:
        """The first state stamped at or after the frame (None if none is)."""
        return next((s for s in self._states if s.header.stamp_ns >= frame.stamp_ns), None)


def _finite_point(p: tuple[float, float]) -> bool:
    return math.isfinite(p[0]) and math.isfinite(p[1])


class Controller:
    """One hand's controller; `step` once per observation (see the module docstring)."""

    def __init__(self, params: ControllerParams, hand: HandConfig) -> None:
        self.params = params
        self.hand = hand
        self.s = 1 if params.direction == "ccw" else -1
        self.validity_ns = int(
            round((params.command_validity_s or hand.motors.command_timeout_ms / 1000) * 1e9)
        )
        theta = math.radians(params.theta_goal_deg)
        problem = goal_problem(hand, params.X_goal_mm, params.Y_goal_mm, theta)
        if problem:  # the pipeline loader refuses it first; in-process callers get this
            raise ValueError(f"controller params X_goal_mm, Y_goal_mm, theta_goal_deg: {problem}")
        self.X_goal_mm = params.X_goal_mm
        self.Y_goal_mm = params.Y_goal_mm
        self.theta_goal_rad = theta
        self.continuous = params.continuous
        self.reset()

    # -- public API ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous frame, the orientation reference and a reached goal."""
        self._prev: _Prev | None = None
        self._theta0: float | None = None
        self._goal_reached = False
        self._delays: deque[tuple[int, int]] = deque(maxlen=DELAY_SAMPLES)  # (stamp, ns)

    def set_goal(self, goal: Goal) -> None:
        """Take a new goal (X, Y, theta, continuous); theta counts from the orientation at
        the next observation when `theta_reference` is "start".

        ValueError with the reason (beltgrip.control.workspace) for a goal outside the
        hand's workspace; the current goal is then kept, untouched."""
        problem = goal_problem(self.hand, goal.x_mm, goal.y_mm, goal.theta_rad)
        if problem:
            raise ValueError(problem)
        self.X_goal_mm = goal.x_mm
        self.Y_goal_mm = goal.y_mm
        self.theta_goal_rad = goal.theta_rad
        self.continuous = goal.continuous
        self._theta0 = None
        self._goal_reached = False

    def hold(self, header: Header, phase: str) -> tuple[HandCommand, ControllerState]:
        """Belts stopped, fingers holding (zero velocities: never open). Forgets the
        previous frame so the next step does no eq. (10) cancellation across the gap."""
        self._prev = None
        return self._hold(header, phase)

    def step(
        self, obs: ObjectObservation, state: HandState, frame_state: HandState | None = None
    ) -> tuple[HandCommand, ControllerState]:
        """The command answering `obs` (its header copied), planned with `state` (the
        newest hand state: where the motors are now). Eqs. (9)-(10) take the belts at the
        frame's stamp from `frame_state`, the hand state nearest the frame (default
        `state`; see `_belts_at`)."""
        p = self.params
        if not obs.found:
            return self.hold(obs.header, "lost_object")
        if not (state.finger_pos_mm.finite() and state.belt_pos_mm.finite()):
            return self.hold(obs.header, "no_hand_state")
        if not state.healthy():  # a motor stale or in fault: the bridge holds too
            return self.hold(obs.header, "motor_fault")
        if frame_state is None or not frame_state.belt_pos_mm.finite():
            frame_state = state
        belts = _belts_at(frame_state, obs.header)  # eqs. (9)-(10): at the frame's stamp
        theta = obs.theta_rad
        if not math.isfinite(theta) or not _finite_point(obs.centroid_mm):
            return self.hold(obs.header, "lost_object")
        dt, prev = self._dt_and_prev(obs.header.stamp_ns)
        try:
            # Perception's contacts, next contacts and betas as they are: the tie rule and
            # its hysteresis are perception's (perception/contacts.py), so the contacts
            # whose accuracy is measured and drawn are the ones the fingers follow.
            contacts = Contacts.of_observation(obs)
        except ContactError:
            return self.hold(obs.header, "lost_object")
        R = eq.eq1_radius_mm(contacts.left, contacts.right)
        if R < p.min_radius_mm:
            return self.hold(obs.header, "lost_object")

        if self._theta0 is None:
            self._theta0 = theta if p.theta_reference == "start" else 0.0
        theta_rel = theta - self._theta0
        if self.continuous:
            dtheta_goal = math.radians(p.continuous_dtheta_goal_deg)
        else:
            dtheta_goal = eq.eq2_goal_rotation_rad(self.theta_goal_rad, theta_rel, self.s)
            if self._goal_reached or dtheta_goal <= math.radians(HOLD_TOLERANCE_DEG):
                self._goal_reached = True
                self._remember(obs, belts)
                cmd, cs = self._hold(obs.header, "goal_reached")
                cs.dtheta_goal_rad = self.s * dtheta_goal
                cs.dt_s = dt
                return cmd, cs

        if p.method == "B":
            out = self._plan_b(obs, state, contacts, R, dt)
        else:
            out = self._plan_prediction(obs, state, belts, contacts, R, dt, dtheta_goal, prev)
        self._remember(obs, belts)
        return out

    # -- internals -----------------------------------------------------------------------
    def _dt_and_prev(self, stamp_ns: int) -> tuple[float, _Prev | None]:
        prev = self._prev
        if prev is not None:
            dt = (stamp_ns - prev.stamp_ns) * 1e-9
            if 0.0 < dt <= self.params.observation_timeout_s:
                return dt, prev
        return self.params.nominal_period_s, None

    def _remember(self, obs: ObjectObservation, belts: tuple[float, float]) -> None:
        self._prev = _Prev(obs.header.stamp_ns, obs.theta_rad, *belts)

    def _eq1(
        self, state: HandState, R: float, psi: float, dt: float, lag: tuple[float, float]
    ) -> tuple[float, float]:
        """Eq. (1) budgets per actuator, per side, in the direction each must move.

        `lag` is each finger's closing still owed to the present contacts
        (`eq.eq1_finger_lag_mm`; f(t) of eq. (1) is the encoder's): it is spent before the
        rotation, so it comes off the closing budget. It is not added to the opening one
        (see `eq.eq1_finger_lag_mm` for why, and what each form did in the simulator)."""
        f, b = self.hand.finger, self.hand.belt
        vf, vb = state.finger_vel_mm_s, state.belt_vel_mm_s
        # Closing is +X for the left finger, -X for the right one; opening the reverse.
        reach_close = (
            eq.max_displacement_mm(vf.left, f.max_vel_mm_s, f.max_acc_mm_s2, dt),
            eq.max_displacement_mm(-vf.right, f.max_vel_mm_s, f.max_acc_mm_s2, dt),
        )
        reach_open = (
            eq.max_displacement_mm(-vf.left, f.max_vel_mm_s, f.max_acc_mm_s2, dt),
            eq.max_displacement_mm(vf.right, f.max_vel_mm_s, f.max_acc_mm_s2, dt),
        )
        # The width is what eq. (1) protects: the fingers' common-mode offset (the
        # K_f,pos translation term of eq. (7), which a held object resists) is not a lag.
        w_lag = 0.5 * (lag[0] + lag[1])
        close = min(reach_close) - w_lag
        open_ = min(reach_open)
        # A rotation in direction s moves the left belt -s*Y and the right belt +s*Y.
        belt = min(
            eq.max_displacement_mm(-self.s * vb.left, b.max_vel_mm_s, b.max_acc_mm_s2, dt),
            eq.max_displacement_mm(self.s * vb.right, b.max_vel_mm_s, b.max_acc_mm_s2, dt),
        )
        return (
            eq.eq1_finger_max_rotation_rad(R, psi, close, open_),
            eq.eq1_belt_max_rotation_rad(R, psi, belt),
        )

    def _finger_positions(self, state: HandState) -> tuple[float, float]:
        """f_l(t), f_r(t) as the paper's equations mean them (the encoder's finger, one
        belt thickness behind the belt surface; `eq.encoder_finger_position_mm`)."""
        fp = state.finger_pos_mm
        return eq.encoder_finger_position_mm(
            fp.left, fp.right, self.hand.geometry.belt_thickness_mm
        )

    def _at_action(
        self, frame: Header, state: HandState, belts: tuple[float, float], R: float, delay_ns: int
    ) -> tuple[HandState, float]:
        """The hand when this frame's command starts to act, and the rotation the belts
        give the object until then (rad, CCW-positive; eq. (9) over the delay).

        Interpretation. Eq. (3) predicts the contacts "at the next frame" from the
        present one, which holds when the command acts at the frame's instant: the
        lock-step simulator, and `actuation_delay_s = 0`. On a live loop the command
        acts `actuation_delay_s` after the exposure (the camera's transfer, perception,
        the controller, the bus, the motor bridge's cycle); meanwhile the motors run
        the previous command, so the object is no longer where the frame saw it and
        the fingers no longer where the newest state put them. Planning from the frame
        as if it were the present aimed the fingers a delay behind a width that a
        corner changes fast: with one frame of delay the lock-step faults bench dropped
        9 of the 23 samples that turn (the square among them; docs/benchmarks.md).
        So the hand is carried to t_frame + delay at its own velocities (as `_belts_at`
        carries it back to the frame), the object is turned by what the belts did over
        the delay (eq. (9): the belts' differential travel / 2R, slip ignored, as in
        eq. (10)), and eq. (3) and (7) plan from there. With no delay: the state as it
        is and no rotation, the paper's equations unchanged.

        What stays the frame's: R, psi, the betas (eqs. (1)-(2)), w_o and phi (eqs.
        (4)-(5)) and the goal's remainder; they change little over one delay, and the
        contacts they come from carry perception's tie rule, which a turned contour
        would not. Eq. (1)'s lag compares the carried fingers with the extremes of the
        turned contour (X only, so no tie is needed): with a delay the lag's contacts
        are the contour's, not perception's refined ones."""
        if delay_ns == 0:
            return state, 0.0
        # Never back before the newest state: a state newer than frame + delay (a slow
        # frame) says where the hand already is, and the command cannot act before it.
        t_ns = max(frame.stamp_ns + delay_ns, state.header.stamp_ns)
        fl, fr = _at_stamp(state.finger_pos_mm, state.finger_vel_mm_s, state, t_ns)
        bl, br = _at_stamp(state.belt_pos_mm, state.belt_vel_mm_s, state, t_ns)
        moved = msgspec.structs.replace(
            state,
            header=msgspec.structs.replace(state.header, stamp_ns=t_ns),
            finger_pos_mm=LR(fl, fr),
            belt_pos_mm=LR(bl, br),
        )
        return moved, eq.eq9_belt_rotation_rad(bl - belts[0], br - belts[1], R)

    def _delay_ns(self, state: HandState) -> int:
        """actuation_delay_s in ns; "measured": the median delay of the newest commands the
        hand states have reported (each counted once, by its stamp; one past the
        observation timeout is a hold or a restart, not the loop's delay, and is left out).
        A hand state is recorded with the session, so a replay measures the same."""
        d = self.params.actuation_delay_s
        if d != "measured":
            return int(round(d * 1e9))
        stamp, lag = state.command_stamp_ns, state.command_delay_ns()
        seen = self._delays[-1][0] if self._delays else None
        if (
            lag is not None
            and stamp != seen
            and 0 <= lag <= self.params.observation_timeout_s * 1e9
        ):
            self._delays.append((stamp, lag))
        if not self._delays:
            return 0
        return int(np.median([ns for _, ns in self._delays]))

    def _plan_prediction(
        self,
        obs: ObjectObservation,
        state: HandState,
        belts: tuple[float, float],
        c: Contacts,
        R: float,
        dt: float,
        dtheta_goal: float,
        prev: _Prev | None,
    ) -> tuple[HandCommand, ControllerState]:
        """Proposed method and Method A: eqs. (1)-(3), (7), then (4)-(5)/(8)-(11) or (12)."""
        p = self.params
        s = self.s
        psi = eq.contact_line_angle_rad(c.left, c.right, s)
        w_o = abs(c.right[0] - c.left[0])
        phi = eq.eq4_phi_rad(w_o, R)
        if p.method == "proposed":
            deflect = eq.eq5_deflection_mm(p.delta_w_mm, phi)
        else:  # Method A deflects by X_m; phi is reported only
            deflect = p.X_m_mm
        deflect = self._clamp_deflection(deflect)
        c_rot = c.rot_center
        contour = obs.contour_mm if len(obs.contour_mm) >= 3 else obs.hull_mm
        pts = np.asarray(contour, dtype=float).reshape(-1, 2)
        if len(pts) == 0 or not np.all(np.isfinite(pts)):
            pts = np.array([c.left, c.right], dtype=float)
        delay_ns = self._delay_ns(state)
        fingers, dth_delay = self._at_action(obs.header, state, belts, R, delay_ns)
        f_l, f_r = self._finger_positions(fingers)
        if fingers is state:  # no delay: the contacts as observed
            x_l, x_r = c.left[0], c.right[0]
        else:  # the contacts' X where the delay leaves the contour
            x = eq.eq3_rotate_points(pts, c_rot, dth_delay)[:, 0]
            x_l, x_r = float(x.min()), float(x.max())
        lag = eq.eq1_finger_lag_mm(x_l, x_r, f_l, f_r, deflect)
        dth_f, dth_b = self._eq1(state, R, psi, dt, lag)
        dth_max = eq.eq1_max_rotation_rad(dth_f, dth_b)
        mag = eq.eq2_desired_rotation_rad(
            p.K_theta, c.beta_left_rad, c.beta_right_rad, dth_max, dtheta_goal
        )
        dtheta_hat = s * mag  # CCW-positive

        # Eq. (3) over the command's own period: from where the delay leaves the object
        # (dth_delay, 0 without one) through the rotation this command asks for.
        pred = eq.eq3_rotate_points(pts, c_rot, dth_delay + dtheta_hat)
        pcl, pcr = eq.eq3_predicted_contacts(pred)
        cpos = eq.eq3_rotate_point(obs.centroid_mm, c_rot, dth_delay + dtheta_hat)

        df = eq.eq7_finger_displacement_mm(
            p.K_f_pos, self.X_goal_mm, cpos[0], pcl[0], pcr[0], f_l, f_r, deflect
        )

        if prev is not None:
            dtheta_obs = obs.theta_rad - prev.theta_rad
            dX_l, dX_r = belts[0] - prev.belt_l_mm, belts[1] - prev.belt_r_mm
            dtheta_b = eq.eq9_belt_rotation_rad(dX_l, dX_r, R)
        else:  # no valid previous frame: nothing to cancel
            dtheta_obs = dtheta_b = 0.0
        if p.method == "proposed":
            tb = eq.eq10_belt_rotation_to_produce_rad(dtheta_hat, dtheta_obs, dtheta_b)
            tb_l = tb_r = tb
        else:
            tb_l, tb_r = eq.eq12_method_a_belt_rotation_rad(dtheta_hat)
        db = eq.eq11_belt_displacement_mm(p.K_b_pos, self.Y_goal_mm, cpos[1], R, tb_l, tb_r)

        cmd, fdisp, bdisp = self._command(obs.header, fingers, df, db, dt)
        cs = self._rotating_state(
            obs.header,
            c,
            R,
            dt,
            psi,
            deflect,
            fdisp,
            bdisp,
            actuation_delay_s=delay_ns * 1e-9,
            dtheta_delay_rad=dth_delay,
            dtheta_f_max_rad=dth_f,
            dtheta_b_max_rad=dth_b,
            dtheta_max_rad=dth_max,
            dtheta_goal_rad=s * dtheta_goal,
            dtheta_hat_rad=dtheta_hat,
            phi_rad=phi,
            dtheta_obs_rad=dtheta_obs,
            dtheta_b_rad=dtheta_b,
            dtheta_hat_b_left_rad=tb_l,
            dtheta_hat_b_right_rad=tb_r,
            predicted_contour_mm=list(map(tuple, pred.tolist())),
            predicted_contact_left_mm=pcl,
            predicted_contact_right_mm=pcr,
            predicted_centroid_mm=cpos,
        )
        return cmd, cs

    def _plan_b(
        self, obs: ObjectObservation, state: HandState, c: Contacts, R: float, dt: float
    ) -> tuple[HandCommand, ControllerState]:
        """Method B: eqs. (13)-(14), present contacts and centroid, fixed belt rate."""
        p = self.params
        f_l, f_r = self._finger_positions(state)
        cx, cy = obs.centroid_mm
        deflect = self._clamp_deflection(p.X_m_mm)
        df = eq.eq13_method_b_finger_displacement_mm(
            p.K_f_pos, self.X_goal_mm, cx, c.left[0], c.right[0], f_l, f_r, deflect
        )
        db = eq.eq14_method_b_belt_displacement_mm(
            p.K_b_pos, self.Y_goal_mm, cy, p.method_b_belt_mm_s, dt, self.s
        )
        cmd, fdisp, bdisp = self._command(obs.header, state, df, db, dt)
        psi = eq.contact_line_angle_rad(c.left, c.right, self.s)
        return cmd, self._rotating_state(obs.header, c, R, dt, psi, deflect, fdisp, bdisp)

    def _rotating_state(
        self,
        header: Header,
        c: Contacts,
        R: float,
        dt: float,
        psi: float,
        deflect: float,
        fdisp: LR,
        bdisp: LR,
        **plan: Any,
    ) -> ControllerState:
        """The state of a rotating frame: the fields every method reports (the present
        contacts, the step, the deflection and the displacements commanded), plus `plan`,
        a method's own terms. One builder, so that the methods' records mean the same in
        the fields they share, which the evaluation compares side by side."""
        return ControllerState(
            header=header,
            method=self.params.method,
            phase="rotating",
            dt_s=dt,
            R_mm=R,
            beta_left_rad=c.beta_left_rad,
            beta_right_rad=c.beta_right_rad,
            contact_left_mm=c.left,
            contact_right_mm=c.right,
            rot_center_mm=c.rot_center,
            psi_rad=psi,
            delta_deflect_mm=deflect,
            finger_disp_mm=fdisp,
            belt_disp_mm=bdisp,
            **plan,
        )

    def _clamp_deflection(self, d: float) -> float:
        """delta_deflect, at most the belt's travel less the squeeze the belt thickness
        already takes (`eq.encoder_finger_position_mm`): the belt's outer surface ends up
        thickness + delta into the object, and past max_deflection_mm the belt bottoms on
        the finger and pressing further pushes the rigid finger into the object."""
        if self.params.clamp_deflection:
            room = self.hand.belt_rubber.max_deflection_mm - self.hand.geometry.belt_thickness_mm
            return min(d, max(room, 0.0))
        return d

    def _command(
        self,
        header: Header,
        state: HandState,
        df: tuple[float, float],
        db: tuple[float, float],
        dt: float,
    ) -> tuple[HandCommand, LR, LR]:
        """Displacements from `state`'s fingers -> velocities (/ dt), clamped to the
        hand's limits (`state` may be the newest one carried to the command's action,
        `_at_action`, which keeps its seq).

        Fingers: the target positions are kept inside the travel (each finger within
        +-max_width/2 of the hand centre; CHOICE: the hand file gives the width range
        only, and the fingers are mounted symmetrically) and the width inside
        [min_width, max_width]; then each velocity is clamped to +-max_vel on its own
        (each finger follows its own contact), and to sqrt(2 a_max |d|), the speed from
        which the finger can still stop at its target at its acceleration limit: the
        paper's d / dt asks for the whole displacement in one frame, which a velocity-mode
        motor with a profile acceleration cannot do, and it then overshoots its target.
        Belts: both velocities are scaled by the same factor when one exceeds max_vel, so
        the rotation/translation mix survives.
        Anything non-finite becomes a hold (zero) rather than a bad command.
        """
        g, f, b = self.hand.geometry, self.hand.finger, self.hand.belt
        fl, fr = state.finger_pos_mm.left, state.finger_pos_mm.right
        half = g.max_width_mm / 2
        tl = min(max(fl + df[0], -half), half)
        tr = min(max(fr + df[1], -half), half)
        width = tr - tl
        if width < g.min_width_mm:  # close symmetrically about the midpoint
            mid = 0.5 * (tl + tr)
            tl, tr = mid - g.min_width_mm / 2, mid + g.min_width_mm / 2
        elif width > g.max_width_mm:
            mid = 0.5 * (tl + tr)
            tl, tr = mid - g.max_width_mm / 2, mid + g.max_width_mm / 2
        vfl = _clamp(_stoppable(tl - fl, dt, f.max_acc_mm_s2), f.max_vel_mm_s)
        vfr = _clamp(_stoppable(tr - fr, dt, f.max_acc_mm_s2), f.max_vel_mm_s)
        vbl, vbr = db[0] / dt, db[1] / dt
        peak = max(abs(vbl), abs(vbr))
        if math.isfinite(peak) and peak > b.max_vel_mm_s:
            k = b.max_vel_mm_s / peak
            vbl, vbr = vbl * k, vbr * k
        if not all(math.isfinite(v) for v in (vfl, vfr, vbl, vbr)):
            vfl = vfr = vbl = vbr = 0.0
        cmd = HandCommand(
            header=header,
            finger_vel_mm_s=LR(vfl, vfr),
            belt_vel_mm_s=LR(vbl, vbr),
            deadline_ns=header.stamp_ns + self.validity_ns,
            method=self.params.method,
            phase="rotating",
            state_seq=state.header.seq,
        )
        return cmd, LR(vfl * dt, vfr * dt), LR(vbl * dt, vbr * dt)

    def _hold(self, header: Header, phase: str) -> tuple[HandCommand, ControllerState]:
        cmd = HandCommand(
            header=header,
            finger_vel_mm_s=LR(0.0, 0.0),
            belt_vel_mm_s=LR(0.0, 0.0),
            deadline_ns=header.stamp_ns + self.validity_ns,
            method=self.params.method,
            phase=phase,
        )
        return cmd, ControllerState(header=header, method=self.params.method, phase=phase)


def _stoppable(d_mm: float, dt_s: float, a_max_mm_s2: float) -> float:
    """d / dt, but no faster than the speed that can brake to rest within |d|."""
    v = d_mm / dt_s
    cap = math.sqrt(2.0 * a_max_mm_s2 * abs(d_mm))
    return math.copysign(min(abs(v), cap), v) if math.isfinite(v) else v


def _clamp(v: float, limit: float) -> float:
    if not math.isfinite(v):
        return v
    return min(max(v, -limit), limit)
