"""Bring-up of the motors against the emulator, through the CLI and the real SDK:
`beltgrip setup-motors`, `beltgrip calibrate fingers`, `beltgrip doctor`, and the bridge
reading the calibration they leave.

The emulator runs in this process (a thread), the verbs as child processes, so each test
drives what a user types. Motors set up one at a time are then put on one bus together
(Emulator.of_motors), as the user daisy-chains them."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from helpers import RX_TIMEOUT_MS

from beltgrip.calibration.store import (
    Calibration,
    CameraCalibration,
    load_calibration,
    now_iso,
    save_calibration,
)
from beltgrip.camera_model import T_hand_camera
from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.dynamixel.bridge import MotorBridge, StartupError
from beltgrip.dynamixel.bus import SdkBus
from beltgrip.dynamixel.emulator import Emulator, Motor, finger_stops
from beltgrip.dynamixel.setup import targets
from beltgrip.hand import load_hand
from beltgrip.pipeline import PIPELINES_DIR

HAND = load_hand()
ROLES = units.ROLES
IDS = {r: m.id for r, m in HAND.motors.by_role().items()}
# Where each finger's encoder reads at its open stop: wherever the screw was at power-up.
TRUE_ZERO = {"finger_left": 5000, "finger_right": -12000}
GAUGE_MM = 20.0
SPEEDUP = 20.0  # the emulated motors move this much faster than the wall clock


def beltgrip(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def calibrate_fingers(
    port: str, cal: Path, gauge_mm: object, *more: str
) -> subprocess.CompletedProcess[str]:
    """`beltgrip calibrate fingers` on `port`, writing `cal`, the gauge given as `gauge_mm`."""
    return beltgrip(
        "calibrate",
        "fingers",
        "--port",
        port,
        "--file",
        str(cal),
        "--gauge-mm",
        str(gauge_mm),
        *more,
        "--yes",
    )


def true_joint(role: str) -> units.Joint:
    return dataclasses.replace(units.joints(HAND)[role], zero_pulses=TRUE_ZERO[role])


def fast_clock() -> Callable[[], float]:
    t0 = time.monotonic()
    return lambda: t0 + SPEEDUP * (time.monotonic() - t0)


def set_up(m: Motor, role: str) -> None:
    """What setup-motors leaves in a motor's EEPROM (its tested list, applied directly)."""
    for name, value in targets(HAND, role):
        m.set(name, value)


@pytest.fixture
def healthy_hand() -> Iterator[Emulator]:
    """Four set-up motors, fingers between their stops, on one bus at the hand's baud."""
    start = {
        IDS["finger_left"]: true_joint("finger_left").mm_to_pulses(-18.0),
        IDS["finger_right"]: true_joint("finger_right").mm_to_pulses(14.0),
    }
    stops = finger_stops(HAND, GAUGE_MM, TRUE_ZERO)
    emu = Emulator(IDS.values(), positions=start, stops=stops, clock=fast_clock())
    for role, i in IDS.items():
        set_up(emu.motors[i], role)
    with emu:
        yield emu


def pipeline_with(tmp_path: Path, calibration: Path, port: str) -> Path:
    """robot.toml's nodes with this test's calibration file and serial port."""
    import tomllib

    raw = tomllib.loads((PIPELINES_DIR / "robot.toml").read_text())
    raw["hand"] = str(PIPELINES_DIR / "hand.toml")
    raw["calibration"] = str(calibration)
    raw["nodes"]["motor_bridge"]["params"]["port"] = port
    path = tmp_path / "robot.json"
    path.write_text(json.dumps(raw))
    return path


# -- the emulator's bring-up behaviour --------------------------------------------------------
def test_a_motor_hears_only_its_own_baud() -> None:
    with Emulator([1]) as emu:  # factory: 57,600 bps
        bus = SdkBus(emu.port, 4_000_000, tries=1, rx_timeout_ms=20)
        assert bus.broadcast_ping() == {}
        bus.set_baud(57_600)
        assert bus.broadcast_ping() == {1: (ct.MODEL_NUMBER_XL330_M288_T, 46)}
        bus.close()


def test_a_new_id_and_baud_take_effect_after_the_reply() -> None:
    with Emulator([1, 2]) as emu:
        bus = SdkBus(emu.port, 57_600, tries=1, rx_timeout_ms=20)
        bus.write(1, "id", 7)  # answered as ID 1, then ID 7 on
        assert sorted(emu.motors) == [2, 7] and bus.read(7, "id") == 7
        with pytest.raises(Exception, match="motor 7"):
            bus.write(7, "id", 2)  # ID 2 is taken: refused (two motors at one ID not emulated)
        bus.write(7, "baud_rate", ct.baud_code(1_000_000))
        assert sorted(bus.broadcast_ping()) == [2]
        bus.set_baud(1_000_000)
        assert sorted(bus.broadcast_ping()) == [7]
        bus.close()


def test_an_end_stop_stalls_the_motor_at_its_goal_current() -> None:
    with Emulator([1], baud=4_000_000, stops={1: (-100.0, 2000.0)}) as emu:
        bus = SdkBus(emu.port, 4_000_000, tries=1, rx_timeout_ms=20)
        bus.write(1, "operating_mode", ct.MODE_CURRENT_BASED_POSITION)
        bus.write(1, "goal_current", 40)
        bus.write(1, "torque_enable", 1)
        bus.write(1, "goal_position", 100_000)
        time.sleep(0.8)  # 2000 pulses at the Velocity Limit's 7,000 pulses/s
        assert bus.read(1, "present_position") == 2000
        assert bus.read(1, "present_current") == 40
        bus.write(1, "goal_position", 1000)  # away from the stop: no push, no current
        time.sleep(0.5)
        assert bus.read(1, "present_current") == 0
        bus.close()


# -- setup-motors -----------------------------------------------------------------------------
def test_setup_motors_moves_a_factory_motor_to_its_id_baud_and_settings() -> None:
    with Emulator([1]) as emu:  # out of the box: ID 1, 57,600 bps
        r = beltgrip("setup-motors", "--port", emu.port, "--motor", "belt_left", "--yes")
        assert r.returncode == 0, r.stderr
        assert list(emu.motors) == [IDS["belt_left"]]
        m = emu.motors[IDS["belt_left"]]
        assert ct.BAUD_RATES[m.get("baud_rate")] == HAND.motors.baud
        for name, value in targets(HAND, "belt_left"):
            assert m.get(name) == value, name
        assert m.get("operating_mode") == ct.MODE_VELOCITY and m.get("return_delay_time") == 0
        assert "id 1 -> 3" in r.stdout and "belt_left: set up as ID 3 at 4000000" in r.stdout


def test_setup_motors_refuses_two_motors_and_a_wrong_model() -> None:
    with Emulator([1, 5]) as emu:
        r = beltgrip("setup-motors", "--port", emu.port, "--motor", "finger_left", "--yes")
        assert r.returncode == 1
        assert "2 motors answer" in r.stderr and "ID 1" in r.stderr and "ID 5" in r.stderr
        assert emu.motors[1].get("baud_rate") == 1  # untouched
    with Emulator([1]) as emu:
        emu.motors[1].set("model_number", 1190)  # an XL330-M077
        r = beltgrip("setup-motors", "--port", emu.port, "--motor", "finger_left", "--yes")
        assert r.returncode == 1 and "model 1190, not an XL330-M288-T" in r.stderr


def test_four_motors_set_up_one_at_a_time_make_a_hand_the_doctor_passes(tmp_path: Path) -> None:
    # Each one new from its box, connected alone (to a bus of its own: the four set-ups run
    # side by side, since each spends its time waiting out the scan's ping timeouts).
    emus = {role: Emulator([1]).start() for role in ROLES}
    try:
        procs = {
            role: subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "beltgrip.cli",
                    "setup-motors",
                    "--port",
                    emu.port,
                    "--motor",
                    role,
                    "--yes",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for role, emu in emus.items()
        }
        for role, proc in procs.items():
            _, err = proc.communicate(timeout=120)
            assert proc.returncode == 0, (role, err)
    finally:
        for emu in emus.values():
            emu.close()
    done = [emus[role].motors[IDS[role]] for role in ROLES]
    cal = tmp_path / "cal.toml"
    _camera_section(cal)
    with Emulator.of_motors(done) as hand:
        r = beltgrip(
            "doctor",
            "--pipeline",
            str(pipeline_with(tmp_path, cal, hand.port)),
            "--no-camera",
            "--no-bus",
        )
    # no finger calibration yet: the one failure, named
    assert r.returncode == 1, r.stdout
    assert "1 of" in r.stdout and "calibration: fingers" in r.stdout.splitlines()[-1]


def _camera_section(path: Path) -> None:
    save_calibration(
        path,
        Calibration(
            hand="hand0",
            camera=CameraCalibration(now_iso(), "", T_hand_camera(HAND), 0.2, 10, "test"),
        ),
    )


# -- calibrate fingers ------------------------------------------------------------------------
def test_calibrate_fingers_finds_each_zero_and_stroke(
    healthy_hand: Emulator, tmp_path: Path
) -> None:
    cal = tmp_path / "cal.toml"
    r = calibrate_fingers(healthy_hand.port, cal, str(GAUGE_MM))
    assert r.returncode == 0, r.stderr
    f = load_calibration(cal).fingers
    assert f is not None and f.gauge_mm == GAUGE_MM
    for role, c in f.by_role().items():
        assert c.open_pulses == TRUE_ZERO[role]
        assert c.stroke_mm == pytest.approx(HAND.geometry.max_width_mm / 2 - GAUGE_MM / 2, abs=0.01)
        assert healthy_hand.motors[IDS[role]].get("led") == 1  # the homing mark
    assert abs(f.width_error_mm) < 0.01


def test_calibrate_fingers_refuses_a_gauge_it_did_not_find(
    healthy_hand: Emulator, tmp_path: Path
) -> None:
    """The block is 20 mm, the user says 10: the closed width disagrees, nothing is written."""
    cal = tmp_path / "cal.toml"
    r = calibrate_fingers(healthy_hand.port, cal, "10")
    assert r.returncode == 1 and "+10.00 mm off" in r.stderr, r.stderr
    assert not cal.exists()


def test_the_bridge_counts_finger_x_from_the_calibration_and_refuses_a_lost_homing(
    healthy_hand: Emulator, tmp_path: Path
) -> None:
    cal = tmp_path / "cal.toml"
    r = calibrate_fingers(healthy_hand.port, cal, str(GAUGE_MM))
    assert r.returncode == 0, r.stderr
    from beltgrip.calibration.fingers import BACKOFF_MM, zero_pulses

    zero = zero_pulses(load_calibration(cal).fingers)
    bus = SdkBus(healthy_hand.port, HAND.motors.baud, rx_timeout_ms=RX_TIMEOUT_MS)
    try:
        bridge = MotorBridge(bus, HAND, finger_zero_pulses=zero)
        state = bridge.start()
        half = HAND.geometry.max_width_mm / 2
        # homing left each finger BACKOFF_MM inside its open stop
        assert state.finger_pos_mm.left == pytest.approx(-half + BACKOFF_MM, abs=0.01)
        assert state.finger_pos_mm.right == pytest.approx(half - BACKOFF_MM, abs=0.01)
        bridge.stop()
        healthy_hand.motors[IDS["finger_right"]].reboot(healthy_hand.clock())  # turn count lost
        with pytest.raises(StartupError, match="finger_right motor has not been homed"):
            MotorBridge(bus, HAND, finger_zero_pulses=zero).start()
        # uncalibrated, it starts (pulse 0 as the open stop, as before)
        MotorBridge(bus, HAND).start()
    finally:
        bus.close()


# -- doctor -----------------------------------------------------------------------------------
@pytest.fixture
def homed_hand(healthy_hand: Emulator, tmp_path: Path) -> tuple[Emulator, Path]:
    cal = tmp_path / "cal.toml"
    _camera_section(cal)
    r = calibrate_fingers(healthy_hand.port, cal, str(GAUGE_MM))
    assert r.returncode == 0, r.stderr
    return healthy_hand, pipeline_with(tmp_path, cal, healthy_hand.port)


def doctor(pipeline: Path) -> subprocess.CompletedProcess[str]:
    return beltgrip("doctor", "--pipeline", str(pipeline), "--no-camera", "--no-bus")


def test_doctor_passes_on_a_healthy_hand(homed_hand: tuple[Emulator, Path], tmp_path: Path) -> None:
    emu, pipeline = homed_hand
    # --port overrides the pipeline's serial port
    elsewhere = pipeline_with(tmp_path, tmp_path / "cal.toml", "/dev/nonexistent-adapter")
    r = beltgrip(
        "doctor", "--pipeline", str(elsewhere), "--port", emu.port, "--no-camera", "--no-bus"
    )
    assert r.returncode == 0, r.stdout
    assert "FAIL" not in r.stdout and "all " in r.stdout
    for role in ROLES:
        assert f"[ok  ] motors/{role}: ID {IDS[role]}, model 1200" in r.stdout


@pytest.mark.parametrize(
    ("fault", "named"),
    [
        ("absent", "motors/belt_right: ID 4 does not answer at any baud (absent)"),
        ("baud", "motors/belt_right: ID 4 absent at 4000000 bps; it answers at 57600 bps"),
        ("mode", "motors/belt_right: settings: operating_mode 3 (want 1)"),
        ("error", "motors/belt_right: health: hardware error bits 32 (overload)"),
    ],
)
def test_doctor_names_the_motor_and_what_is_wrong(
    homed_hand: tuple[Emulator, Path], fault: str, named: str
) -> None:
    emu, pipeline = homed_hand
    m = emu.motors[IDS["belt_right"]]
    with emu.lock:
        if fault == "absent":
            emu.faults[m.id].absent = True
        elif fault == "baud":
            m.set("baud_rate", ct.baud_code(57_600))
        elif fault == "mode":
            m.set("operating_mode", ct.MODE_POSITION)
        else:
            m.set_hardware_error(ct.HW_OVERLOAD)
    r = doctor(pipeline)
    assert r.returncode == 1
    assert f"[FAIL] {named}" in r.stdout, r.stdout
    failing = [ln for ln in r.stdout.splitlines() if ln.startswith("[FAIL]")]
    assert all("belt_right" in ln for ln in failing), failing  # the others stay ok
    assert "->" in failing[0]  # a hint


def test_doctor_no_motors_checks_the_rest(
    homed_hand: tuple[Emulator, Path], tmp_path: Path
) -> None:
    _, pipeline = homed_hand
    elsewhere = pipeline_with(tmp_path, tmp_path / "cal.toml", "/dev/nonexistent-adapter")
    r = beltgrip("doctor", "--pipeline", str(elsewhere), "--no-motors", "--no-camera", "--no-bus")
    assert r.returncode == 0, r.stdout
    assert "motors/" not in r.stdout and "[ok  ] calibration: fingers" in r.stdout
    r = beltgrip("doctor", "--pipeline", str(elsewhere), "--no-camera", "--no-bus")
    assert (
        r.returncode == 1
        and "[FAIL] motors/port: /dev/nonexistent-adapter does not exist" in r.stdout
    )


def test_doctor_help_and_a_bad_pipeline() -> None:
    assert beltgrip("doctor", "--help").returncode == 0
    assert beltgrip("setup-motors", "--help").returncode == 0
    assert beltgrip("calibrate", "fingers", "--help").returncode == 0
    r = beltgrip("doctor", "--pipeline", "/nonexistent.toml")
    assert r.returncode == 2 and "no such pipeline file" in r.stderr


# -- the rehearsal the docs describe: `beltgrip emulator` in place of the hand ------------------
def _emulator(tmp_path: Path, *flags: str) -> tuple[subprocess.Popen[str], Path]:
    link = tmp_path / "dxl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "beltgrip.cli", "emulator", "--link", str(link), *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert str(link) in proc.stdout.readline()  # the pty's path, printed once it serves
    return proc, link


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    assert proc.wait(timeout=10) == 0


def test_the_bring_up_rehearses_against_beltgrip_emulator(tmp_path: Path) -> None:
    proc, link = _emulator(tmp_path, "--factory")
    try:
        r = beltgrip("setup-motors", "--port", str(link), "--motor", "finger_right", "--yes")
        assert r.returncode == 0, r.stderr
        assert "finger_right: set up as ID 2 at 4000000" in r.stdout
    finally:
        _stop(proc)
    proc, link = _emulator(tmp_path, "--gauge-mm", "20")
    try:
        cal = tmp_path / "cal.toml"
        _camera_section(cal)
        r = calibrate_fingers(str(link), cal, "20", "--speed-mm-s", "6")
        assert r.returncode == 0, r.stderr
        r = doctor(pipeline_with(tmp_path, cal, str(link)))
        assert r.returncode == 0, r.stdout
    finally:
        _stop(proc)
