"""The Controller: phases, methods, signs, symmetry, clamps, time step from stamps."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrip.control import equations as eq
from beltgrip.control.controller import (
    GOAL_TOLERANCE_DEG,
    HOLD_TOLERANCE_DEG,
    Controller,
    ControllerParams,
    StateHistory,
)
from beltgrip.hand import load_hand
from beltgrip.perception.contacts import Contacts, ContactTracker, analyse
from beltgrip.perception.pipeline import PerceptionParams
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import (
    LR,
    ControllerState,
    Goal,
    HandCommand,
    HandState,
    Header,
    MotorHealth,
    ObjectObservation,
)

HAND = load_hand()
PERIOD_NS = 23_000_000
TIE = PerceptionParams().contact_tie_mm


def rect(a: float, w: float = 30.0, h: float = 20.0, c=(0.0, -41.0)) -> list[tuple[float, float]]:
    pts = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    return [(float(x), float(y)) for x, y in eq.eq3_rotate_points(pts, (0.0, 0.0), a) + c]


def observation(
    seq: int,
    poly,
    theta: float,
    stamp_ns: int | None = None,
    direction: str = "ccw",
    contacts: Contacts | None = None,
) -> ObjectObservation:
    """A found object whose contour and hull are `poly`, its contacts perception's (the
    contact analysis of `poly` for `direction`, or `contacts`)."""
    arr = np.asarray(poly)
    c = tuple(arr.mean(axis=0))
    if contacts is None:
        contacts = analyse(arr, arr, direction, TIE)
    return ObjectObservation(
        header=Header(seq=seq, stamp_ns=seq * PERIOD_NS if stamp_ns is None else stamp_ns),
        found=True,
        contour_mm=[(float(x), float(y)) for x, y in arr],
        hull_mm=[(float(x), float(y)) for x, y in arr],
        centroid_mm=(float(c[0]), float(c[1])),
        theta_rad=theta,
        **contacts.observation_fields(),
    )


def hand_state(
    seq: int = 0,
    f: tuple[float, float] = (-15.0, 15.0),
    fv: tuple[float, float] = (0.0, 0.0),
    b: tuple[float, float] = (0.0, 0.0),
    bv: tuple[float, float] = (0.0, 0.0),
) -> HandState:
    return HandState(
        header=Header(seq=seq, stamp_ns=seq * PERIOD_NS),
        finger_pos_mm=LR(*f),
        finger_vel_mm_s=LR(*fv),
        belt_pos_mm=LR(*b),
        belt_vel_mm_s=LR(*bv),
        current_ma=[0.0] * 4,
        hw_error=[0] * 4,
        torque_enabled=True,
    )


def mirror_poly(poly):
    return [(-x, y) for x, y in poly]


def mirror_state(s: HandState) -> HandState:
    """x -> -x swaps the fingers and negates their X; belts swap sides, Y unchanged."""
    fp, fv, bp, bv = s.finger_pos_mm, s.finger_vel_mm_s, s.belt_pos_mm, s.belt_vel_mm_s
    return hand_state(
        s.header.seq,
        (-fp.right, -fp.left),
        (-fv.right, -fv.left),
        (bp.right, bp.left),
        (bv.right, bv.left),
    )


def test_params_come_from_a_pipeline_table_and_bad_ones_are_named() -> None:
    p = msgspec.convert({"method": "A", "K_theta": 0.2, "continuous": True}, ControllerParams)
    assert (p.method, p.K_theta, p.K_f_pos, p.delta_w_mm) == ("A", 0.2, 0.5, 4.7)
    with pytest.raises(msgspec.ValidationError, match="K_thetta"):
        msgspec.convert({"K_thetta": 0.2}, ControllerParams)
    with pytest.raises(msgspec.ValidationError, match="method"):
        msgspec.convert({"method": "C"}, ControllerParams)
    with pytest.raises(ValueError, match="theta_goal_deg"):
        ControllerParams(direction="cw")  # +360 deg against a clockwise rotation
    with pytest.raises(ValueError, match="K_b_pos"):
        ControllerParams(K_b_pos=math.nan)
    # the contact tie and its hysteresis are perception's now (PerceptionParams)
    with pytest.raises(msgspec.ValidationError, match="contact_keep_factor"):
        msgspec.convert({"contact_keep_factor": 3.0}, ControllerParams)


def test_command_answers_the_frame_and_round_trips() -> None:
    c = Controller(ControllerParams(), HAND)
    obs = observation(7, rect(0.3), 0.0, stamp_ns=1_000_000_000)
    cmd, cs = c.step(obs, hand_state())
    assert cmd.header == obs.header and cs.header == obs.header
    assert cmd.deadline_ns == obs.header.stamp_ns + int(HAND.motors.command_timeout_ms * 1e6)
    assert (cmd.method, cmd.phase, cs.phase) == ("proposed", "rotating", "rotating")
    assert decode(HandCommand, encode(cmd)) == cmd
    assert decode(ControllerState, encode(cs)) == cs


@pytest.mark.parametrize("method", ["proposed", "A", "B"])
def test_ccw_turns_the_left_belt_down_and_the_right_belt_up(method: str) -> None:
    # centroid on the Y goal: no translation term, only the rotation
    c = Controller(ControllerParams(method=method), HAND)
    cmd, cs = c.step(observation(0, rect(0.3), 0.0), hand_state(bv=(-20.0, 20.0)))
    assert cmd.belt_vel_mm_s.left < 0 < cmd.belt_vel_mm_s.right
    assert cmd.belt_vel_mm_s.left == pytest.approx(-cmd.belt_vel_mm_s.right)
    if method != "B":
        assert cs.dtheta_hat_rad > 0
        # the contour turns CCW: predicted = present rotated by dtheta_hat about c_rot
        want = eq.eq3_rotate_points(np.array(rect(0.3)), (0, -41), cs.dtheta_hat_rad)
        assert np.array(cs.predicted_contour_mm) == pytest.approx(want)
    cw = Controller(ControllerParams(method=method, direction="cw", theta_goal_deg=-360), HAND)
    cmd2, cs2 = cw.step(observation(0, rect(-0.3), 0.0, direction="cw"), hand_state(bv=(20, -20)))
    assert cmd2.belt_vel_mm_s.left > 0 > cmd2.belt_vel_mm_s.right
    if method != "B":
        assert cs2.dtheta_hat_rad == pytest.approx(-cs.dtheta_hat_rad)


@pytest.mark.parametrize("method", ["proposed", "A", "B"])
def test_mirroring_the_scene_mirrors_the_commands(method: str) -> None:
    polys = [rect(0.4, c=(1.0, -43.0)), rect(0.43, c=(1.2, -42.8))]
    states = [
        hand_state(0, (-16.0, 13.0), (1.0, -2.0), (0.0, 0.0), (-10.0, 12.0)),
        hand_state(1, (-15.5, 12.6), (2.0, -3.0), (-0.3, 0.25), (-11.0, 13.0)),
    ]
    thetas = [0.4, 0.45]
    ccw = Controller(ControllerParams(method=method), HAND)
    cw = Controller(ControllerParams(method=method, direction="cw", theta_goal_deg=-360), HAND)
    for k in range(2):
        a, sa = ccw.step(observation(k, polys[k], thetas[k]), states[k])
        mirrored = observation(k, mirror_poly(polys[k]), -thetas[k], direction="cw")
        b, sb = cw.step(mirrored, mirror_state(states[k]))
        assert b.finger_vel_mm_s.left == pytest.approx(-a.finger_vel_mm_s.right)
        assert b.finger_vel_mm_s.right == pytest.approx(-a.finger_vel_mm_s.left)
        assert b.belt_vel_mm_s.left == pytest.approx(a.belt_vel_mm_s.right)
        assert b.belt_vel_mm_s.right == pytest.approx(a.belt_vel_mm_s.left)
        assert sb.dtheta_hat_rad == pytest.approx(-sa.dtheta_hat_rad)
        assert sb.delta_deflect_mm == pytest.approx(sa.delta_deflect_mm)


def test_lost_object_holds_and_resumes_without_stale_cancellation() -> None:
    c = Controller(ControllerParams(), HAND)
    c.step(observation(0, rect(0.3), 0.0), hand_state(0))
    lost = ObjectObservation(header=Header(seq=1, stamp_ns=PERIOD_NS), found=False, reason="x")
    cmd, cs = c.step(lost, hand_state(1, b=(-1.0, 1.0)))
    assert cmd.header == lost.header and (cmd.phase, cs.phase) == ("lost_object", "lost_object")
    assert (cmd.finger_vel_mm_s, cmd.belt_vel_mm_s) == (LR(0.0, 0.0), LR(0.0, 0.0))
    # back: no previous frame to compare with, so nothing is cancelled and dt is nominal
    cmd, cs = c.step(observation(2, rect(0.5), 0.2), hand_state(2, b=(-2.0, 2.0)))
    assert cs.phase == "rotating"
    assert (cs.dtheta_obs_rad, cs.dtheta_b_rad) == (0.0, 0.0)
    assert cs.dt_s == pytest.approx(ControllerParams().nominal_period_s)


@pytest.mark.parametrize("state", ["stale", "fault"])
def test_a_motor_not_ok_holds_and_resumes_without_stale_cancellation(state: str) -> None:
    """The bridge holds the hand while any motor is not ok; the controller holds with it,
    rather than plan on positions it cannot trust, and resumes afresh."""
    c = Controller(ControllerParams(), HAND)
    c.step(observation(0, rect(0.3), 0.0), hand_state(0))
    sick = msgspec.structs.replace(
        hand_state(1, b=(-1.0, 1.0)),
        health=[MotorHealth("ok")] * 3 + [MotorHealth(state, "no status packet")],  # type: ignore[arg-type]
    )
    cmd, cs = c.step(observation(1, rect(0.4), 0.1), sick)
    assert (cmd.phase, cs.phase) == ("motor_fault", "motor_fault")
    assert (cmd.finger_vel_mm_s, cmd.belt_vel_mm_s) == (LR(0.0, 0.0), LR(0.0, 0.0))
    cmd, cs = c.step(observation(2, rect(0.5), 0.2), hand_state(2, b=(-2.0, 2.0)))
    assert cs.phase == "rotating" and (cs.dtheta_obs_rad, cs.dtheta_b_rad) == (0.0, 0.0)


def test_degenerate_radius_holds() -> None:
    c = Controller(ControllerParams(), HAND)
    tiny = rect(0.3, w=0.5, h=0.4)  # R ~ 0.3 mm < min_radius_mm
    cmd, cs = c.step(observation(0, tiny, 0.0), hand_state())
    assert cs.phase == "lost_object" and cmd.belt_vel_mm_s == LR(0.0, 0.0)
    # no hull and no contacts: perception's zero defaults give R = 0
    bare = ObjectObservation(header=Header(seq=1, stamp_ns=PERIOD_NS), found=True)
    cmd, cs = c.step(bare, hand_state())
    assert cs.phase == "lost_object" and cmd.finger_vel_mm_s == LR(0.0, 0.0)


def test_cancellation_uses_observed_minus_belt_rotation() -> None:
    c = Controller(ControllerParams(), HAND)
    s0 = hand_state(0, bv=(-30.0, 30.0))
    c.step(observation(0, rect(0.3), 0.0), s0)
    # belts moved 0.2 mm each way (R = 9.01 mm -> 0.0222 rad), the object turned 0.05 rad
    s1 = hand_state(1, b=(-0.2, 0.2), bv=(-30.0, 30.0))
    cmd, cs = c.step(observation(1, rect(0.35), 0.05), s1)
    assert cs.dt_s == pytest.approx(PERIOD_NS * 1e-9)
    assert cs.dtheta_obs_rad == pytest.approx(0.05)
    assert cs.dtheta_b_rad == pytest.approx(0.2 / cs.R_mm)
    want = cs.dtheta_hat_rad - (0.05 - 0.2 / cs.R_mm)
    assert cs.dtheta_hat_b_left_rad == pytest.approx(want)
    # Method A ignores the difference (eq. 12)
    a = Controller(ControllerParams(method="A"), HAND)
    a.step(observation(0, rect(0.3), 0.0), s0)
    _, csa = a.step(observation(1, rect(0.35), 0.05), s1)
    assert csa.dtheta_hat_b_left_rad == csa.dtheta_hat_b_right_rad == csa.dtheta_hat_rad
    assert csa.delta_deflect_mm == 1.25


def test_proposed_deflection_follows_phi() -> None:
    """phi of eq. (4) derived from the geometry, not read back from the controller: the
    contacts of a w x h rectangle turned by a are diagonal corners, so w_o / (2 r) is the
    cosine of the diagonal's angle to the belts, atan(h / w) - a."""
    c = Controller(ControllerParams(clamp_deflection=False), HAND)
    _, cs = c.step(observation(0, rect(0.3), 0.0), hand_state())
    phi = math.atan2(20.0, 30.0) - 0.3
    assert cs.phi_rad == pytest.approx(phi)
    assert cs.delta_deflect_mm == pytest.approx(4.7 * math.sin(phi))


def test_proposed_deflection_is_clamped_to_the_belt_travel() -> None:
    """delta_w = 20 mm on the unturned 30 x 20 rectangle asks for 20 sin(atan(2/3)) =
    11.1 mm, past the belt's travel less its thickness: the clamp caps it there."""
    room = HAND.belt_rubber.max_deflection_mm - HAND.geometry.belt_thickness_mm
    want = 20.0 * math.sin(math.atan2(20.0, 30.0))
    assert want > room + 1.0  # the case exercises the clamp
    free = Controller(ControllerParams(delta_w_mm=20.0, clamp_deflection=False), HAND)
    _, cs = free.step(observation(0, rect(0.0), 0.0), hand_state())
    assert cs.delta_deflect_mm == pytest.approx(want)
    clamped = Controller(ControllerParams(delta_w_mm=20.0), HAND)
    _, cs2 = clamped.step(observation(0, rect(0.0), 0.0), hand_state())
    assert cs2.delta_deflect_mm == pytest.approx(room)


@pytest.mark.parametrize("keep_factor", [1.0, PerceptionParams().contact_keep_factor])
def test_noise_on_a_flat_edge_does_not_flip_the_contact(keep_factor: float) -> None:
    """A right triangle whose 20 mm leg lies on the left belt within a pixel of flat, its
    bottom corner 0.05 mm and 0.2 mm further out on alternate frames (hull noise), its
    contacts perception's (contacts.ContactTracker, frame after frame). Without the tie
    hysteresis (factor 1) the left contact jumps between the leg's ends every frame, and
    phi and delta_deflect with it: the limit cycle that stalled L shapes. With it the
    contact stays on the tie's vertex, the one the rotation swings out."""
    legs = np.array([[-10.0, -10.0], [10.0, -10.0], [-10.0, 10.0]])
    tracker = ContactTracker("ccw", TIE, keep_factor=keep_factor)
    c = Controller(ControllerParams(), HAND)
    lefts, deflects = [], []
    for k in range(6):
        a = -math.asin((0.05 if k % 2 == 0 else 0.2) / 20.0)
        poly = eq.eq3_rotate_points(legs, (0.0, 0.0), a) + (0.0, -41.0)
        centroid = tuple(poly.mean(axis=0))
        contacts = Contacts.of_sides(*tracker.step(poly, poly, centroid, a))
        _, cs = c.step(observation(k, poly, a, contacts=contacts), hand_state(k))
        lefts.append(cs.contact_left_mm)
        deflects.append(cs.delta_deflect_mm)
    assert lefts[0][1] == pytest.approx(-31.0, abs=0.2)  # tied: the top corner
    if keep_factor == 1.0:
        assert all(p[1] == pytest.approx(-51.0, abs=0.2) for p in lefts[1::2])
        assert max(deflects) - min(deflects) > 1.0
    else:
        assert all(p[1] == pytest.approx(-31.0, abs=0.2) for p in lefts)
        assert max(deflects) - min(deflects) < 0.1


def test_method_b_turns_belts_at_the_fixed_rate() -> None:
    c = Controller(ControllerParams(method="B"), HAND)
    cmd, cs = c.step(observation(0, rect(0.3), 0.0), hand_state())
    assert cmd.belt_vel_mm_s == LR(pytest.approx(-3.3), pytest.approx(3.3))
    # translation toward Y_goal: object 2 mm low -> both belts + 0.1 * 2 mm per frame
    cmd, _ = c.step(observation(1, rect(0.3, c=(0.0, -43.0)), 0.0), hand_state(1))
    dt = PERIOD_NS * 1e-9
    assert cmd.belt_vel_mm_s.left == pytest.approx(-3.3 + 0.2 / dt)


def test_goal_reached_holds_until_a_new_goal() -> None:
    c = Controller(ControllerParams(theta_goal_deg=90.0), HAND)
    c.step(observation(0, rect(0.0), 1.0), hand_state(0))  # reference: theta 1.0
    cmd, cs = c.step(observation(1, rect(0.3), 1.0 + math.radians(89.6)), hand_state(1))
    assert cs.phase == "goal_reached" and cmd.belt_vel_mm_s == LR(0.0, 0.0)
    assert cmd.finger_vel_mm_s == LR(0.0, 0.0)
    # latched: a later frame still holds even if the angle drifts back
    _, cs = c.step(observation(2, rect(0.3), 1.0 + math.radians(80)), hand_state(2))
    assert cs.phase == "goal_reached"
    c.set_goal(Goal(header=Header(seq=0, stamp_ns=0), x_mm=0, y_mm=-41, theta_rad=math.pi))
    _, cs = c.step(observation(3, rect(0.3), 2.0), hand_state(3))
    assert cs.phase == "rotating"
    assert cs.dtheta_goal_rad == pytest.approx(math.pi)  # counted from theta 2.0
    with pytest.raises(ValueError, match="finite"):
        c.set_goal(Goal(header=Header(seq=0, stamp_ns=0), x_mm=math.inf, y_mm=0, theta_rad=0))


def test_the_controller_stops_inside_the_tolerance_a_trial_is_judged_by() -> None:
    """The controller's estimate has its own error, so it holds only once the estimate is
    within HOLD_TOLERANCE_DEG, inside the simulator's GOAL_TOLERANCE_DEG: 0.8 deg short
    (inside the judge's band) it still turns toward the goal; 0.4 deg short it holds."""
    assert HOLD_TOLERANCE_DEG < GOAL_TOLERANCE_DEG
    c = Controller(ControllerParams(theta_goal_deg=90.0), HAND)
    c.step(observation(0, rect(0.0), 0.0), hand_state(0))
    _, cs = c.step(observation(1, rect(0.3), math.radians(89.2)), hand_state(1))
    assert cs.phase == "rotating"
    assert cs.dtheta_goal_rad == pytest.approx(math.radians(0.8))  # what it still turns
    _, cs = c.step(observation(2, rect(0.3), math.radians(89.6)), hand_state(2))
    assert cs.phase == "goal_reached"


def test_continuous_mode_never_reaches_a_goal() -> None:
    c = Controller(ControllerParams(continuous=True), HAND)
    for k, th in enumerate([0.0, 10.0, 40.0]):
        _, cs = c.step(observation(k, rect(0.3), th), hand_state(k))
        assert cs.phase == "rotating"
        assert cs.dtheta_goal_rad == pytest.approx(2 * math.pi)


def test_belt_rotation_spans_the_frames_interval_whatever_state_is_paired() -> None:
    """Eqs. (9)-(10) on a live bus: each frame is planned with the newest hand state, which
    can be several frames newer than the frame, by a different amount each time. Belts at
    a constant speed turn the object exactly as eq. (9) says, so between two frames the
    belts' rotation equals the observed one and there is nothing to cancel, whichever
    states were paired. (Paired as they came, the belts' share read 0 when two frames
    met the same state, and eq. (10) reversed the belts.)"""
    v, T = 30.0, PERIOD_NS * 1e-9

    def state_at(k: int) -> HandState:
        return hand_state(k, b=(-v * k * T, v * k * T), bv=(-v, v))

    c = Controller(ControllerParams(), HAND)
    R = c.step(observation(0, rect(0.3), 0.0), state_at(0))[1].R_mm
    newer_by = [2, 2, 0, 3, 1, 1, 0, 2]  # frames between each frame and its paired state
    for k, j in enumerate(newer_by, start=1):
        cmd, cs = c.step(observation(k, rect(0.3), k * v * T / R), state_at(k + j))
        assert cs.phase == "rotating"
        assert cs.dtheta_obs_rad == pytest.approx(v * T / R)
        assert cs.dtheta_b_rad == pytest.approx(cs.dtheta_obs_rad), (k, j)
        assert cs.dtheta_hat_b_left_rad == pytest.approx(cs.dtheta_hat_rad)


def test_the_frames_own_state_makes_eq9_exact_while_the_belts_accelerate() -> None:
    """The controller node passes the first hand state at or after each frame as
    `frame_state`: with it, eq. (9) spans exactly the frames' interval even while the
    belts accelerate (the newest state, frames later, is only first-order right then)."""
    a, T = 1600.0, PERIOD_NS * 1e-9  # the belts' acceleration limit, mm/s^2

    def state_at(k: int) -> HandState:
        t = k * T
        return hand_state(k, b=(-a * t * t / 2, a * t * t / 2), bv=(-a * t, a * t))

    c = Controller(ControllerParams(), HAND)
    R = c.step(observation(0, rect(0.3), 0.0), state_at(2), state_at(0))[1].R_mm
    for k, j in enumerate([0, 3, 1, 2], start=1):  # the newest state, j frames newer
        turned = a * (k * T) ** 2 / 2 / R  # what the belts turned since frame 0
        prev = a * ((k - 1) * T) ** 2 / 2 / R
        _, cs = c.step(observation(k, rect(0.3), turned), state_at(k + j), state_at(k))
        assert cs.dtheta_b_rad == pytest.approx(turned - prev)
        assert cs.dtheta_hat_b_left_rad == pytest.approx(cs.dtheta_hat_rad)


def test_a_delay_plans_from_where_the_belts_leave_the_object() -> None:
    """actuation_delay_s: eq. (3) turns the contour by what the belts do until the command
    acts (eq. (9) over the delay) plus dtheta_hat, and the fingers are commanded from
    where their velocity has carried them by then."""
    T, v, fv = PERIOD_NS * 1e-9, 40.0, (5.0, -5.0)
    poly = rect(0.3)
    moving = hand_state(0, fv=fv, bv=(-v, v))  # CCW: left belt -Y, right belt +Y
    plain = Controller(ControllerParams(), HAND)
    late = Controller(ControllerParams(actuation_delay_s=T), HAND)
    _, cs0 = plain.step(observation(0, poly, 0.0), moving)
    cmd1, cs1 = late.step(observation(0, poly, 0.0), moving)
    assert cs0.dtheta_delay_rad == 0.0
    assert cs1.dtheta_delay_rad == pytest.approx(v * T / cs1.R_mm)  # (dX_r - dX_l) / 2R
    turned = eq.eq3_rotate_points(
        np.asarray(poly), cs1.rot_center_mm, cs1.dtheta_delay_rad + cs1.dtheta_hat_rad
    )
    np.testing.assert_allclose(cs1.predicted_contour_mm, turned, atol=1e-9)
    # With the belts still, the delayed plan is the plain plan of the fingers where their
    # velocity takes them over the delay.
    still = hand_state(0, fv=fv)
    ahead = hand_state(0, f=(-15.0 + fv[0] * T, 15.0 + fv[1] * T), fv=fv)
    cmd2, cs2 = late.step(observation(0, poly, 0.0), still)
    cmd3, _ = Controller(ControllerParams(), HAND).step(observation(0, poly, 0.0), ahead)
    assert cs2.dtheta_delay_rad == 0.0
    assert cmd2.finger_vel_mm_s.left == pytest.approx(cmd3.finger_vel_mm_s.left)
    assert cmd2.finger_vel_mm_s.right == pytest.approx(cmd3.finger_vel_mm_s.right)
    assert cmd2.finger_vel_mm_s != plain.step(observation(0, poly, 0.0), still)[0].finger_vel_mm_s
    # A state already as new as the command's action carries nothing further.
    at_action = msgspec.structs.replace(still, header=Header(seq=0, stamp_ns=PERIOD_NS))
    cmd4, _ = Controller(ControllerParams(actuation_delay_s=T), HAND).step(
        observation(0, poly, 0.0), at_action
    )
    cmd5, _ = Controller(ControllerParams(), HAND).step(observation(0, poly, 0.0), still)
    assert cmd4.finger_vel_mm_s.left == pytest.approx(cmd5.finger_vel_mm_s.left)
    assert cmd1.header == observation(0, poly, 0.0).header  # it still answers its frame
    # A state newer than frame + delay (a slow frame) is where the hand already is: it is
    # not carried back to the instant the command could have acted.
    newer = msgspec.structs.replace(still, header=Header(seq=0, stamp_ns=2 * PERIOD_NS))
    cmd6, _ = Controller(ControllerParams(actuation_delay_s=T), HAND).step(
        observation(0, poly, 0.0), newer
    )
    cmd7, _ = Controller(ControllerParams(), HAND).step(observation(0, poly, 0.0), newer)
    assert cmd6.finger_vel_mm_s.left == pytest.approx(cmd7.finger_vel_mm_s.left)
    assert cmd6.finger_vel_mm_s.right == pytest.approx(cmd7.finger_vel_mm_s.right)


def test_a_measured_delay_is_the_median_the_hand_states_report() -> None:
    """actuation_delay_s = "measured": each command's delay counted once (by its stamp), the
    median of the newest ones planned for as a fixed delay would be; none yet, or only one
    past the observation timeout, is no delay."""
    v = 40.0
    poly = rect(0.3)

    def reporting(stamp: int, lag_ms: float) -> HandState:
        return msgspec.structs.replace(
            hand_state(0, bv=(-v, v)),
            command_stamp_ns=stamp,
            command_applied_ns=stamp + int(lag_ms * 1e6),
        )

    measured = ControllerParams(actuation_delay_s="measured")
    c = Controller(measured, HAND)

    def delay(state: HandState) -> float:
        return c.step(observation(0, poly, 0.0), state)[1].actuation_delay_s

    assert delay(hand_state(0, bv=(-v, v))) == 0  # no command yet
    assert delay(reporting(5, 400.0)) == 0  # past the observation timeout: a hold
    assert delay(reporting(10, 18.0)) == pytest.approx(0.018)
    assert delay(reporting(11, 30.0)) == pytest.approx(0.024)  # the median of two
    assert delay(reporting(11, 30.0)) == pytest.approx(0.024)  # the same command: once
    for k in range(3):
        last = delay(reporting(12 + k, 20.0))
    assert last == pytest.approx(0.020)  # one slow command among five does not move it
    _, cs = c.step(observation(0, poly, 0.0), reporting(14, 20.0))
    _, fixed = Controller(ControllerParams(actuation_delay_s=0.020), HAND).step(
        observation(0, poly, 0.0), hand_state(0, bv=(-v, v))
    )
    assert cs.dtheta_delay_rad == pytest.approx(fixed.dtheta_delay_rad) != 0
    assert cs.dtheta_delay_rad == pytest.approx(v * 0.020 / cs.R_mm)
    c.reset()
    assert delay(hand_state(0, bv=(-v, v))) == 0  # reset forgets the measurements
    p = msgspec.convert({"actuation_delay_s": "measured"}, ControllerParams)
    assert p.actuation_delay_s == "measured"
    with pytest.raises(msgspec.ValidationError, match="actuation_delay_s"):
        msgspec.convert({"actuation_delay_s": "auto"}, ControllerParams)


@pytest.mark.parametrize("value", [-0.01, math.nan, 0.5, "auto"])
def test_a_delay_that_cannot_be_is_refused_by_name(value: float | str) -> None:
    """Negative, not finite, longer than the observation timeout (the command would answer
    a frame the controller calls stale), or a word other than "measured"."""
    with pytest.raises(ValueError, match="actuation_delay_s"):
        ControllerParams(actuation_delay_s=value)


def test_state_history_finds_each_frames_own_state_and_forgets_a_restarted_source() -> None:
    h = StateHistory(4)
    assert h.at_frame(Header(seq=0, stamp_ns=0)) is None
    for k in range(6):
        h.add(hand_state(k))
    # the first state at or after the frame; the oldest ones fell out of the history
    assert h.at_frame(Header(seq=3, stamp_ns=3 * PERIOD_NS)).header.seq == 3
    assert h.at_frame(Header(seq=2, stamp_ns=2 * PERIOD_NS + 1)).header.seq == 3
    assert h.at_frame(Header(seq=0, stamp_ns=0)).header.seq == 2
    assert h.at_frame(Header(seq=9, stamp_ns=9 * PERIOD_NS)) is None
    # the source restarted (stamps from 0 again): its old states must not answer
    h.add(hand_state(1))
    assert h.at_frame(Header(seq=2, stamp_ns=2 * PERIOD_NS)) is None
    assert h.at_frame(Header(seq=0, stamp_ns=0)).header.seq == 1


def test_time_step_comes_from_stamps() -> None:
    def run(period_ns: int) -> list[HandCommand]:
        c = Controller(ControllerParams(), HAND)
        out = []
        for k, a in enumerate([0.3, 0.31, 0.32]):
            cmd, _ = c.step(observation(k, rect(a), a - 0.3, stamp_ns=k * period_ns), hand_state(k))
            out.append(cmd)
        return out

    a1, a2 = run(PERIOD_NS), run(PERIOD_NS)
    assert a1 == a2  # a replay reproduces the commands exactly
    slow = run(2 * PERIOD_NS)
    # same scene, twice the period: eq. (14)-style rates and budgets change with dt
    assert slow[2].belt_vel_mm_s != a1[2].belt_vel_mm_s
    # a non-increasing stamp is a gap, not a negative dt
    c = Controller(ControllerParams(), HAND)
    c.step(observation(0, rect(0.3), 0.0, stamp_ns=10 * PERIOD_NS), hand_state(0))
    _, cs = c.step(observation(1, rect(0.3), 0.0, stamp_ns=10 * PERIOD_NS), hand_state(1))
    assert cs.dt_s == pytest.approx(ControllerParams().nominal_period_s)


def test_beta_zero_from_perception_stops_the_rotation() -> None:
    # the controller uses perception's contacts and betas as given (no hull needed)
    obs = ObjectObservation(
        header=Header(seq=0, stamp_ns=0),
        found=True,
        centroid_mm=(0.0, -41.0),
        contact_left_mm=(-15.0, -41.0),
        contact_right_mm=(15.0, -41.0),
        next_left_mm=(-15.0, -30.0),
        next_right_mm=(15.0, -50.0),
        beta_left_rad=0.0,
        beta_right_rad=0.7,
    )
    _, cs = Controller(ControllerParams(), HAND).step(obs, hand_state())
    assert cs.phase == "rotating" and cs.dtheta_hat_rad == 0.0


@pytest.mark.parametrize(
    "field, value",
    [("contact_left_mm", (math.nan, -41.0)), ("next_right_mm", (15.0, math.inf))]
    + [("beta_left_rad", math.nan), ("beta_right_rad", -math.inf)],
)
def test_non_finite_contacts_or_betas_hold(field: str, value) -> None:
    """Perception's contacts are used as they are, so one that is not finite holds
    (lost_object) rather than reaching the equations."""
    obs = msgspec.structs.replace(observation(0, rect(0.3), 0.0), **{field: value})
    cmd, cs = Controller(ControllerParams(), HAND).step(obs, hand_state())
    assert cs.phase == "lost_object" and cmd.belt_vel_mm_s == LR(0.0, 0.0)


@settings(max_examples=150, deadline=None)
@given(
    a=st.floats(-3.2, 3.2),
    w=st.floats(2.0, 58.0),
    h=st.floats(2.0, 40.0),
    cx=st.floats(-20.0, 20.0),
    cy=st.floats(-70.0, -10.0),
    fl=st.floats(-40.0, 0.0),
    fr=st.floats(0.0, 40.0),
    fv=st.floats(-10.0, 10.0),
    bv=st.floats(-80.0, 80.0),
    th=st.floats(-20.0, 20.0),
    period_ns=st.integers(1, 10**9),
    method=st.sampled_from(["proposed", "A", "B"]),
)
def test_commands_are_finite_and_inside_the_limits(
    a, w, h, cx, cy, fl, fr, fv, bv, th, period_ns, method
) -> None:
    c = Controller(ControllerParams(method=method, observation_timeout_s=2.0), HAND)
    for k in range(2):
        obs = observation(k, rect(a + 0.05 * k, w, h, (cx, cy)), th + k, stamp_ns=k * period_ns)
        cmd, cs = c.step(obs, hand_state(k, (fl, fr), (fv, -fv), (k * bv, -k * bv), (bv, -bv)))
        for v in (*msgspec.structs.astuple(cmd.finger_vel_mm_s),):
            assert math.isfinite(v) and abs(v) <= HAND.finger.max_vel_mm_s + 1e-9
        for v in (*msgspec.structs.astuple(cmd.belt_vel_mm_s),):
            assert math.isfinite(v) and abs(v) <= HAND.belt.max_vel_mm_s + 1e-9
        encode(cs)  # every intermediate encodes (finite numbers)
        assert all(
            math.isfinite(x)
            for x in (cs.dt_s, cs.R_mm, cs.dtheta_max_rad, cs.dtheta_hat_rad, cs.phi_rad)
        )
