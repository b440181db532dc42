"""Physics of the simulated belt gripper, asserted with tolerances (issue 3, "done means")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, Header
from beltgrip.sim.model import object_friction
from beltgrip.sim.objects import sample
from beltgrip.sim.rules import GOAL_TOLERANCE_DEG
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()


def cmd(sim: Simulator, finger: tuple[float, float], belt: tuple[float, float]) -> HandCommand:
    return HandCommand(
        Header(sim.seq, sim.stamp_ns), LR(*finger), LR(*belt), sim.stamp_ns + 1_000_000_000
    )


def run(sim: Simulator, seconds: float, finger=(0.0, 0.0), belt=(0.0, 0.0)) -> None:
    for _ in range(round(seconds / sim.params.control_period_s)):
        if sim.status != "running":
            return
        sim.step(cmd(sim, finger, belt))


@pytest.mark.parametrize(("size", "v"), [("large", 10.0), ("small", 6.0)])
def test_circle_turns_at_v_over_r(size: str, v: float) -> None:
    """Belts at -v / +v (left / right): omega = v / r, counter-clockwise, within 5 %."""
    obj = sample("circle", size)
    r = max(math.hypot(*p) for p in obj.outline_mm)
    sim = Simulator(HAND, obj, SimParams(), seed=0)
    run(sim, 0.5, belt=(-v, v))  # past the belts' acceleration ramp
    th0, t0 = sim.truth().theta_rad, sim.sim_time_s
    run(sim, 4.0, belt=(-v, v))
    tr = sim.truth()
    omega = (tr.theta_rad - th0) / (tr.sim_time_s - t0)
    assert tr.status in ("running", "success")
    assert omega == pytest.approx(v / r, rel=0.05)
    # it turned in place: the centroid stayed between the belts
    assert abs(tr.x_mm) < 1.0 and abs(tr.y_mm - HAND.geometry.belt_mid_y_mm) < 1.0


def test_square_held_with_belts_stopped_and_falls_when_opened() -> None:
    sim = Simulator(HAND, sample("square"), SimParams(stall_s=60.0), seed=0)
    x0, y0, th0 = sim.object_pose_mm()
    fl, fr = sim.finger_pos_mm()
    assert fr - fl < 30.0  # squeezed: narrower than the square
    assert sim.grasp_force_n()[0] > 0.5 and sim.grasp_force_n()[1] < -0.5
    run(sim, 10.0)
    x, y, th = sim.object_pose_mm()
    assert sim.status == "running"
    assert math.hypot(x - x0, y - y0) < 0.5
    assert abs(th - th0) < math.radians(0.5)
    # open both fingers (left toward -X, right toward +X): it falls
    run(sim, 2.0, finger=(-3.0, 3.0))
    tr = sim.truth()
    assert tr.status == "drop", tr.detail
    assert tr.y_mm < y0 - 10


def test_fingers_that_cannot_follow_the_width_drop_or_jam_a_rectangle() -> None:
    """Section III-A1: rotating a rectangle needs the width to change; held fingers
    cannot follow, so the rectangle falls out or jams (stall)."""
    sim = Simulator(HAND, sample("rectangle"), SimParams(stall_s=5.0), seed=0)
    run(sim, 30.0, belt=(-10.0, 10.0))
    tr = sim.truth()
    assert tr.status in ("drop", "stall"), (tr.status, tr.detail)
    assert tr.theta_rad - sample("rectangle").marker_angle_rad < math.radians(180)


def _squeezed_square_turn_deg(angle_deg: float, friction_scale: float) -> float:
    """Rotation (deg, + CCW) of the large square in 1.5 s, pinched at `angle_deg` from
    flat with the nominal squeeze and the belts stopped."""
    sim = Simulator(
        HAND,
        sample("square"),
        SimParams(init_angle_deg=angle_deg, friction_scale=friction_scale),
        seed=0,
    )
    th0 = sim.object_pose_mm()[2]
    run(sim, 1.5)
    assert sim.status == "running", sim.truth().detail
    return math.degrees(sim.object_pose_mm()[2] - th0)


def test_grasp_force_turns_a_polygon_squeezed_at_an_angle() -> None:
    """Section III-A2: a square pinched at its corners (phi != 0) with belts stopped is
    turned toward the flat orientation by the grasp force, unless friction holds it.

    Coulomb statics for two horizontal pinch forces N at opposite corners: the couple
    N h is held by the friction couple F w only while F / N = h / w = tan(phi) <= mu,
    phi = 45 deg - alpha (the line between the contacts) for a square turned alpha from
    flat; the weight adds mg / 2N (~0.06) on the belt that carries more of it, and the
    belt's wrap round the corner gives some back. So the turn arises from the physics
    only where the friction cone says so: at alpha = 4 deg (tan phi = 0.87, ~0.93 with the
    weight) it slips with mu = 0.72 and holds with mu = 1.08, and at alpha = 15 deg
    (tan phi = 0.58) it holds with the default mu = 0.9. A soft-friction creep (what this
    test caught before the noslip pass: ~0.5 deg/s at 15 deg) fails the holds."""
    mu = object_friction(load_hand(), sample("square"))
    alpha = 4.0
    tan_phi = math.tan(math.radians(45.0 - alpha))
    assert 0.8 * mu < tan_phi < 1.2 * mu  # guard: the two cases straddle the bound
    slipping = _squeezed_square_turn_deg(alpha, 0.8)
    assert slipping < -0.5 * alpha  # toward flat, by most of the way
    assert slipping > -1.5 * alpha  # and not through it
    assert abs(_squeezed_square_turn_deg(alpha, 1.2)) < 0.1
    assert abs(_squeezed_square_turn_deg(15.0, 1.0)) < 0.1
    # flat on the belts (faces, not corners, on the belts: the pinch forces meet at the
    # centroid's height, no couple) nothing turns it
    assert abs(_squeezed_square_turn_deg(0.0, 1.0)) < 0.1


def test_belt_compliance_deflects_more_with_a_deeper_squeeze() -> None:
    soft = Simulator(HAND, sample("square"), SimParams(init_squeeze_mm=0.5), seed=0)
    hard = Simulator(HAND, sample("square"), SimParams(init_squeeze_mm=1.5), seed=0)
    d_soft, d_hard = soft.belt_deflection_mm()[0].max(), hard.belt_deflection_mm()[0].max()
    assert 0.1 < d_soft < d_hard <= HAND.belt_rubber.max_deflection_mm + 1e-6
    assert hard.grasp_force_n()[0] > 1.5 * soft.grasp_force_n()[0]


def test_finger_velocity_and_acceleration_limits() -> None:
    sim = Simulator(HAND, sample("circle", "small"), SimParams(), seed=0)
    f = HAND.finger
    fl0 = sim.finger_pos_mm()[0]
    sim.step(cmd(sim, (-100.0, 0.0), (0.0, 0.0)))  # opening the left finger, far too fast
    v1 = sim.hand_state().finger_vel_mm_s.left
    assert -f.max_acc_mm_s2 * sim.params.control_period_s * 1.5 < v1 < 0
    run(sim, 0.5, finger=(-100.0, 0.0))
    hs = sim.hand_state()
    assert hs.finger_vel_mm_s.left == pytest.approx(-f.max_vel_mm_s, rel=0.05)
    assert hs.finger_pos_mm.left < fl0
    assert hs.belt_vel_mm_s.left == 0.0


def test_same_seed_same_inputs_bit_identical() -> None:
    p = SimParams(noise_sigma=3.0, init_jitter_deg=2.0, init_jitter_mm=0.5, drop_prob=0.2)

    def trajectory(seed: int) -> tuple[np.ndarray, list[bytes], list[bool]]:
        sim = Simulator(HAND, sample("hexagon"), p, seed=seed)
        qs, imgs, drops = [], [], []
        for k in range(60):
            sim.step(cmd(sim, (0.3, -0.3), (-8.0, 8.0 if k % 7 else 4.0)))
            qs.append(sim.data.qpos.copy())
            drops.append(sim.frame_dropped())
            if k % 20 == 0:
                imgs.append(sim.render()[0].data)
        return np.array(qs), imgs, drops

    a, b, c = trajectory(3), trajectory(3), trajectory(4)
    assert a[0].tobytes() == b[0].tobytes()
    assert a[1] == b[1] and a[2] == b[2]
    assert a[0].tobytes() != c[0].tobytes()  # the jitter follows the seed
    assert a[1] != c[1]


def test_trial_status_success_stall_timeout() -> None:
    sim = Simulator(HAND, sample("circle"), SimParams(goal_deg=20.0), seed=0)
    run(sim, 5.0, belt=(-10.0, 10.0))
    tr = sim.truth()
    assert tr.status == "success" and tr.contact_left and tr.contact_right
    # success within GOAL_TOLERANCE_DEG, not at exactly 20.0 (the controller holds inside
    # it, within HOLD_TOLERANCE_DEG of its own estimate)
    assert 20 - GOAL_TOLERANCE_DEG <= math.degrees(tr.theta_rad - sim._theta0) < 20
    ended_at = tr.header.seq
    sim.step(None)
    assert sim.truth().status == "success" and ended_at + 1 == sim.seq  # latched
    held = Simulator(HAND, sample("square"), SimParams(stall_s=1.0), seed=0)
    run(held, 2.0)
    assert held.status == "stall" and 1.0 <= held.sim_time_s < 1.1
    slow = Simulator(HAND, sample("circle"), SimParams(timeout_s=0.5), seed=0)
    run(slow, 1.0, belt=(-2.0, 2.0))
    assert slow.status == "timeout" and slow.sim_time_s == pytest.approx(0.5, abs=0.03)
    # clockwise goal: belts the other way
    cw = Simulator(HAND, sample("circle"), SimParams(goal_deg=-10.0), seed=0)
    run(cw, 3.0, belt=(10.0, -10.0))
    assert cw.status == "success"


def test_a_rattling_held_object_is_a_failure_to_rotate_not_a_timeout() -> None:
    """Belts reversing every 0.5 s swing a held circle +-~10 deg with no net progress:
    the object keeps leaving the anchor band and may lose a belt for a frame, which
    reset the old stall timer, so it ran to the time limit. Net progress decides now:
    stall at stall_s, well before timeout_s. A circle turning steadily still times out."""
    params = SimParams(stall_s=3.0, timeout_s=8.0)
    sim = Simulator(HAND, sample("circle"), params, seed=0)
    swing = []
    while sim.status == "running" and sim.sim_time_s < 10.0:
        v = 20.0 if int(sim.sim_time_s / 0.5) % 2 else -20.0
        sim.step(cmd(sim, (0.0, 0.0), (-v, v)))
        swing.append(math.degrees(sim.truth().theta_rad - sim._theta0))
    tr = sim.truth()
    assert max(swing) - min(swing) > 2 * params.stall_deg  # it did rattle
    assert tr.status == "stall", (tr.status, tr.detail)
    assert tr.contact_left and tr.contact_right  # and it is still held
    assert params.stall_s <= tr.sim_time_s < params.timeout_s
    steady = Simulator(HAND, sample("circle"), params, seed=0)
    run(steady, 10.0, belt=(-2.0, 2.0))
    assert steady.status == "timeout", steady.truth().detail


def test_belt_reaches_delta_w_and_bottoms_at_its_room() -> None:
    """The paper's delta_w (Table 2) fits behind the belt: the rectangle on its hard
    orientation (30 mm sides on the belts) with each finger where eq. (7) puts it at
    phi = 90 deg (delta_w + the belt's thickness past contact) deflects the belt by at
    least delta_w; pressed twice as far, no segment goes more than 0.2 mm past the room
    (the belt bottoms on the finger's frame, hand.toml max_deflection_mm)."""
    from beltgrip.control.controller import ControllerParams

    delta_w = ControllerParams().delta_w_mm
    room = HAND.belt_rubber.max_deflection_mm
    nominal = delta_w + HAND.geometry.belt_thickness_mm
    assert room >= nominal  # the hand file's room admits eq. (7) at phi = 90 deg
    sim = Simulator(
        HAND, sample("rectangle"), SimParams(init_angle_deg=90.0, init_squeeze_mm=nominal)
    )
    dl, dr = sim.belt_deflection_mm()
    assert min(dl.max(), dr.max()) >= delta_w
    deep = Simulator(
        HAND, sample("rectangle"), SimParams(init_angle_deg=90.0, init_squeeze_mm=2 * room)
    )
    run(deep, 1.0)
    dl, dr = deep.belt_deflection_mm()
    assert max(dl.max(), dr.max()) <= room + 0.2
    assert max(dl.max(), dr.max()) >= room - 0.2  # it did bottom


def test_expired_command_stops_the_belts() -> None:
    sim = Simulator(HAND, sample("circle"), SimParams(), seed=0)
    old = HandCommand(Header(0, 0), LR(0, 0), LR(-10, 10), deadline_ns=0)
    for _ in range(20):
        sim.step(old)
    assert sim.hand_state().belt_vel_mm_s.right == 0.0


def test_belts_bear_the_objects_weight_and_report_it_as_motor_current() -> None:
    """Held still, the two belts together carry the object's weight along -Y (the load
    the belt motors drive against), and the hand state reports it as belt current."""
    sim = Simulator(HAND, sample("square"), SimParams())
    sim.step(None)
    left, right = sim.belt_load_n()
    weight = sim.obj.mass_g * 1e-3 * 9.81
    assert left < 0 and right < 0
    assert left + right == pytest.approx(-weight, rel=0.05)
    cur = sim.hand_state().current_ma
    kt = HAND.motor.torque_constant_nm_per_a
    r = HAND.belt.drive_radius_mm * 1e-3
    assert cur[2] == pytest.approx(abs(left) * r / kt * 1000)
    assert cur[3] == pytest.approx(abs(right) * r / kt * 1000)


def test_tipping_threshold_is_converged_in_the_belt_segment_count() -> None:
    """The open-loop tipping test of beltgrip.bench.belt_convergence (the large rectangle
    at 92 deg, fingers pressed 4.5 mm past contact and held, belts turning it): the
    friction that tips it must not move with the belt's discretisation by more than the
    stated tolerance. At the default segment count and at twice it (the step halved with
    it, which keeps the belt's line density), the threshold lies within +-0.1 of one value:
    the study measured 0.98 at 24 segments and 0.88 at 48, 1.4 kg/m (results/
    belt-convergence/README.md). Before the segments tilted along the belt, 12 and 48 segments
    gave 0.90 and 1.22: not a result. The tolerance is 10 % of the friction."""
    from beltgrip.bench.belt_convergence import tips

    defaults = SimParams()
    n, dt = defaults.belt_segments, defaults.physics_dt_s
    mu_c, tol, squeeze = 0.93, 0.1, 4.5
    for segments, step in ((n, dt), (2 * n, dt / 2)):
        assert not tips(segments, step, squeeze, mu_c - tol, 3.0)[0], (segments, "tipped")
        assert tips(segments, step, squeeze, mu_c + tol, 3.0)[0], (segments, "held")


def test_belt_segments_lie_along_the_dent() -> None:
    """Each segment's capsule is tilted along the chord between its neighbours (model.py,
    the slope tendons): put a dent into each belt, set the tilts as the slope equality
    asks, and every capsule's axis has the chord's slope, on both belts and at the ends
    (where the neighbour is the idler, undeflected). Guards the signs of `slopes()`."""
    import mujoco

    sim = Simulator(HAND, sample("circle"), SimParams(), seed=0)
    m, d = sim.model, sim.data
    n = sim.params.belt_segments
    dent = 3e-3 * np.sin(np.linspace(0.0, np.pi, n + 2)[1:-1]) ** 2  # m, 0 at the idlers
    dent[: n // 3] *= 0.3  # asymmetric: the slopes differ along the belt
    for side in "lr":
        for k in range(n):
            d.qpos[m.jnt_qposadr[m.joint(f"seg_{side}{k}").id]] = dent[k]
    for side in "lr":
        for k in range(n):
            d.qpos[m.jnt_qposadr[m.joint(f"tilt_{side}{k}").id]] = 0.0
    mujoco.mj_forward(m, d)
    for side in "lr":  # tilt = -(tendon length with no tilt), so that the length is 0
        lengths = [float(d.ten_length[m.tendon(f"slope_{side}{k}").id]) for k in range(n)]
        for k in range(n):
            d.qpos[m.jnt_qposadr[m.joint(f"tilt_{side}{k}").id]] = -lengths[k]
    mujoco.mj_forward(m, d)
    for side in "lr":
        # the segments' surface points (body origins) and the idlers, undeflected, half a
        # segment beyond the end segments
        xs = [float(d.xpos[m.body(f"belt_{side}{k}").id][0]) for k in range(n)]
        ys = [float(d.xpos[m.body(f"belt_{side}{k}").id][1]) for k in range(n)]
        x_idler = xs[0] - (1 if side == "r" else -1) * dent[0]
        half = 0.5 * (ys[0] - ys[1])
        for k in range(n):
            up = (xs[k - 1], ys[k - 1]) if k > 0 else (x_idler, ys[0] + half)
            down = (xs[k + 1], ys[k + 1]) if k < n - 1 else (x_idler, ys[-1] - half)
            chord = (up[0] - down[0]) / (up[1] - down[1])  # dx / dy along the belt
            axis = d.geom_xmat[m.geom(f"bgeom_{side}{k}").id].reshape(3, 3)[:, 2]
            # the equality sets the angle to the chord's slope (small angles, as the
            # string model itself), so the axis' slope is tan(chord): 0.43 for 0.40 here
            assert axis[0] / axis[1] == pytest.approx(math.tan(chord), abs=1e-3), (side, k)
        assert max(abs(np.diff(xs))) > 1e-3  # the dent is there, 3 mm deep


def test_a_period_in_parts_moves_as_the_period_and_a_late_command_acts_from_its_part() -> None:
    """Simulator.advance, the real-time simulator's stepping (nodes/hil_sim.py): under a
    steady command the parts of a period end where the period does; the frame (seq, stamp,
    the trial's status) moves on only when its last part is done; a command that arrives
    mid-period moves the belts from that part on, not from the period's start."""
    whole = Simulator(HAND, sample("square"), SimParams(), seed=0)
    parts = Simulator(HAND, sample("square"), SimParams(), seed=0)
    belts = (-8.0, 8.0)
    for sim in (whole, parts):
        run(sim, 3 * sim.params.control_period_s, belt=belts)  # the belts up to speed
    for _ in range(4):
        whole.step(cmd(whole, (0.0, 0.0), belts))
        seq, stamp, ends = parts.seq, parts.stamp_ns, []
        while not ends or not ends[-1]:
            ends.append(parts.advance(cmd(parts, (0.0, 0.0), belts), 10))
            assert (parts.seq, parts.stamp_ns) == (
                (seq + 1, whole.stamp_ns) if ends[-1] else (seq, stamp)
            )
        assert ends == [False] * (len(ends) - 1) + [True] and len(ends) == -(-parts.n_sub // 10)
    np.testing.assert_allclose(parts.data.qpos, whole.data.qpos, rtol=0, atol=1e-12)
    assert parts.truth().theta_rad == pytest.approx(whole.truth().theta_rad, abs=1e-12)
    parts.advance(cmd(parts, (0.0, 0.0), belts), 1)
    with pytest.raises(RuntimeError, match="middle of a period"):
        parts.step(cmd(parts, (0.0, 0.0), belts))

    at_start = Simulator(HAND, sample("square"), SimParams(), seed=0)
    late = Simulator(HAND, sample("square"), SimParams(), seed=0)
    half = late.n_sub // 2
    at_start.step(cmd(at_start, (0.0, 0.0), belts))
    late.advance(cmd(late, (0.0, 0.0), (0.0, 0.0)), half)
    assert late.hand_state().belt_pos_mm == LR(0.0, 0.0)
    assert late.advance(cmd(late, (0.0, 0.0), belts), late.n_sub)  # to the period's end only
    moved, moved_late = at_start.hand_state().belt_pos_mm.right, late.hand_state().belt_pos_mm.right
    assert 0.0 < moved_late < 0.6 * moved, (moved_late, moved)


def test_the_hand_state_reports_when_each_command_was_first_applied() -> None:
    """HandState.command_stamp_ns / command_applied_ns, as the motor bridge reports them:
    in lock-step a command acts at its own frame's stamp (no delay); one applied a frame
    late, or from the middle of a period (advance), reports when it first acted."""
    sim = Simulator(HAND, sample("circle"), SimParams(), seed=0)
    s = sim.hand_state()
    assert (s.command_stamp_ns, s.command_applied_ns) == (0, 0)
    sim.step(cmd(sim, (0.0, 0.0), (-5.0, 5.0)))
    sim.step(cmd(sim, (0.0, 0.0), (-5.0, 5.0)))  # frame 1's command at frame 1
    s = sim.hand_state()
    assert (
        s.command_stamp_ns
        == s.command_applied_ns
        == sim.stamp_ns - int(round(sim.params.control_period_s * 1e9))
    )
    late = cmd(sim, (0.0, 0.0), (-5.0, 5.0))  # frame k's command, applied from frame k + 1
    sim.step(None)
    sim.step(late)
    s = sim.hand_state()
    lag = s.command_applied_ns - s.command_stamp_ns  # stamps round to the ns each frame
    assert lag == pytest.approx(sim.params.control_period_s * 1e9, abs=1)
    sim.step(late)  # the same command again: first applied as before
    assert sim.hand_state().command_applied_ns == s.command_applied_ns
    mid = cmd(sim, (0.0, 0.0), (-5.0, 5.0))
    sim.advance(mid, 7)
    sim.advance(msgspec_replace_stamp(mid, mid.header.stamp_ns + 1), 3)
    s = sim.hand_state()
    step_ns = sim.model.opt.timestep * 1e9
    assert s.command_applied_ns - mid.header.stamp_ns == pytest.approx(7 * step_ns, abs=1)


def msgspec_replace_stamp(c: HandCommand, stamp_ns: int) -> HandCommand:
    return HandCommand(
        Header(c.header.seq + 1, stamp_ns), c.finger_vel_mm_s, c.belt_vel_mm_s, c.deadline_ns
    )
