"""The camera calibration through pyrealsense2's software device, the capture node and
perception: frames of a mis-mounted camera go through the SDK as a camera's do, the
calibration made from them goes into the calibration file, capture publishes its pose in
CameraInfo, and perception then measures hand millimetres where the object truly is."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("pyrealsense2")

from helpers import client_session, launch, wait_until, write_pipeline  # noqa: E402
from test_calibration_camera import (  # noqa: E402
    BOARD,
    MOUNTS,
    NOMINAL,
    TOL_DEG,
    TOL_MM,
    target_frames,
)
from test_capture_sdk import HAND, INTR, _drain  # noqa: E402

from beltgrip.calibration import store  # noqa: E402
from beltgrip.calibration.camera import calibrate, difference, face_placement  # noqa: E402
from beltgrip.camera_model import T_hand_camera  # noqa: E402
from beltgrip.capture.realsense import CapturedFrame, RealSenseCapture, sdk  # noqa: E402
from beltgrip.capture.settings import CaptureSettings  # noqa: E402
from beltgrip.capture.synthetic import SyntheticD405  # noqa: E402
from beltgrip.perception import synthetic as syn  # noqa: E402
from beltgrip.perception.pipeline import Perception, PerceptionParams  # noqa: E402
from beltgrip.schemas import topics  # noqa: E402
from beltgrip.schemas.codec import decode  # noqa: E402
from beltgrip.schemas.messages import CameraInfo  # noqa: E402
from beltgrip.sim.target import Picture, degrade, perturbed, render_view  # noqa: E402

MOUNT = MOUNTS[0]
T_TRUE = perturbed(NOMINAL, *MOUNT)
W, H = INTR.width, INTR.height


def _through_sdk(frames: list[np.ndarray], T_calibrated: list[float] | None) -> list:
    """The capture code's messages for `frames` pushed through a software D405 (colour
    only: the calibration and perception here use no depth)."""
    dev = SyntheticD405(INTR, 90)
    cap = RealSenseCapture(
        dev.device, CaptureSettings(depth=False), HAND, live=False, T_calibrated=T_calibrated
    )
    cap.start()
    t0 = time.time() * 1e3

    def feed() -> None:
        for i, bgr in enumerate(frames, start=1):
            dev.push(i, t0 + i * 1000 / 90, bgr, None, domain="global_time")
            time.sleep(0.03)  # paced: the live queue keeps only the newest frames

    feeder = threading.Thread(target=feed)
    feeder.start()
    got = _drain(cap, len(frames))
    feeder.join()
    cap.stop()
    assert len(got) == len(frames)
    return got


def _bgr(f: CapturedFrame) -> np.ndarray:
    return np.frombuffer(f.color.data, np.uint8).reshape(H, W, 3).copy()


def object_scene(info: CameraInfo, x: float, y: float, theta: float) -> np.ndarray:
    """The camera at T_TRUE seeing a 30 mm square (perception's test object, with its
    marker) at hand (x, y, theta) between two belts, drawn at 20 px/mm on the face plane."""
    ppm, cx, cy = 20.0, 0.0, -40.0
    w, h = 100.0, 90.0  # mm around (cx, cy)
    img = np.empty((int(h * ppm), int(w * ppm), 3), np.uint8)
    img[:] = syn.BACKDROP

    def fill(pts_mm: np.ndarray, colour: tuple[int, int, int]) -> None:
        px = (pts_mm[:, 0] - cx) * ppm + img.shape[1] / 2 - 0.5
        py = -(pts_mm[:, 1] - cy) * ppm + img.shape[0] / 2 - 0.5
        q = np.round(np.column_stack((px, py)) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(img, [q], colour, cv2.LINE_AA, 4)

    world = syn.place(syn.square(), x, y, theta)
    g = HAND.geometry
    y0, y1 = g.belt_top_y_mm - g.belt_length_mm, g.belt_top_y_mm
    xl, xr = world[:, 0].min(), world[:, 0].max()
    fill(np.array([[xl - 12, y0], [xl, y0], [xl, y1], [xl - 12, y1]]), syn.BELT)
    fill(np.array([[xr, y0], [xr + 12, y0], [xr + 12, y1], [xr, y1]]), syn.BELT)
    fill(world, syn.OBJECT)
    fill(syn.place(syn.circle(2.5, 64) + np.array([7.0, 0.0]), x, y, theta), syn.MARKER)
    pic = Picture(img, ppm, cx, cy, g.face_z_mm)
    clean = render_view([pic], info, T_TRUE, background_bgr=syn.BACKDROP)
    return degrade(clean, noise_sigma=2.0, seed=7)


def test_calibrated_through_the_sdk_and_perception_measures_the_true_position(
    tmp_path: Path,
) -> None:
    place = face_placement(HAND)
    # 1. the target through the SDK, as the calibration command sees it: nominal pose
    seen = _through_sdk(target_frames(MOUNT, place, n=4), None)
    info_nominal = seen[0].info
    assert info_nominal.T_hand_camera == T_hand_camera(HAND)
    assert info_nominal.distortion == pytest.approx(list(INTR.coeffs))
    est = calibrate([_bgr(f) for f in seen], info_nominal, BOARD, place)
    dt, deg = difference(est.T_hand_camera, T_TRUE)
    assert np.linalg.norm(dt) < TOL_MM and deg < TOL_DEG
    # 2. into the calibration file, and back as a node reads it
    path = tmp_path / "hand0.toml"
    cam = store.CameraCalibration(
        made=store.now_iso(), serial="SYNTH0001", T_hand_camera=est.as_list(),
        reprojection_px=est.rms_px, views=est.views, target=BOARD.describe(),
    )  # fmt: skip
    store.update_calibration(path, hand="hand0", camera=cam)
    cal, _line = store.for_node(path)
    assert cal is not None and cal.camera is not None
    # 3. capture with the calibration: every CameraInfo carries it
    x, y, theta = 1.5, -40.0, 0.3
    scene = object_scene(info_nominal, x, y, theta)
    got = _through_sdk([scene] * 3, cal.camera.T_hand_camera)
    info_cal = got[-1].info
    assert info_cal.T_hand_camera == est.as_list()
    assert info_cal.plane_distance_mm != pytest.approx(HAND.camera.distance_mm, abs=0.5)
    # 4. perception: at the true position with the calibrated pose, off with the nominal
    obs_cal = Perception(PerceptionParams(), HAND).step(got[-1].color, info_cal)
    obs_nom = Perception(PerceptionParams(), HAND).step(got[-1].color, info_nominal)
    assert obs_cal.found and obs_nom.found, (obs_cal.reason, obs_nom.reason)
    err_cal = np.hypot(*(np.array(obs_cal.centroid_mm) - (x, y)))
    err_nom = np.hypot(*(np.array(obs_nom.centroid_mm) - (x, y)))
    print(f"centroid error: calibrated {err_cal:.3f} mm, nominal {err_nom:.3f} mm")
    assert err_cal < 0.3
    assert err_nom > 1.5


def _record(path: Path, frames: list[np.ndarray], serial: str) -> None:
    """A .db3 recording of a software D405 (`serial`) streaming `frames`, colour only."""
    rs = sdk()
    dev = SyntheticD405(INTR, 90, serial=serial)
    rec = rs.recorder(str(path), dev.device)
    cap = RealSenseCapture(rec, CaptureSettings(depth=False), HAND, live=False)
    cap.start()
    t0 = 1_700_000_000_000.0
    for i, bgr in enumerate(frames, start=1):
        dev.push(i, t0 + i * 1000 / 90, bgr, None, domain="global_time")
        time.sleep(0.03)
    assert len(_drain(cap, len(frames))) == len(frames)
    cap.stop()
    del cap, rec  # the recorder writes the file when released


def test_the_capture_node_publishes_the_pipelines_calibration_and_warns_of_another_camera(
    tmp_path: Path,
) -> None:
    bag = tmp_path / "session.db3"
    _record(bag, target_frames(MOUNT, face_placement(HAND), n=3), serial="SYNTH0001")
    T_cal = T_TRUE.reshape(-1).tolist()
    store.update_calibration(
        tmp_path / "cal.toml",
        hand="hand0",
        camera=store.CameraCalibration(
            made=store.now_iso(), serial="OTHER0002", T_hand_camera=T_cal,
            reprojection_px=0.1, views=3, target=BOARD.describe(),
        ),
    )  # fmt: skip
    params = {"bag": bag.name, "real_time": False, "depth": False, "start_delay_s": 3.0}
    pipeline, port = write_pipeline(
        tmp_path,
        {"cam": {"type": "capture", "on_exit": "stop_all", "params": params}},
        calibration="cal.toml",
    )
    infos: list[CameraInfo] = []
    lock = threading.Lock()

    def on(sample) -> None:
        with lock:
            infos.append(decode(CameraInfo, sample.payload.to_bytes()))

    proc = launch(pipeline)
    session = client_session(port)
    try:
        session.declare_subscriber(topics.key("camera.info"), on)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert wait_until(lambda: len(infos) == 3, 5), out
    finally:
        if proc.poll() is None:
            proc.kill()
        session.close()
    assert all(i.T_hand_camera == T_cal for i in infos)
    assert f"calibration {tmp_path / 'cal.toml'}: camera" in out
    assert "camera pose: calibrated" in out and "from nominal" in out
    assert "made with camera 'OTHER0002', this is 'SYNTH0001'" in out


def test_a_calibration_that_is_no_rigid_transform_stops_capture_with_the_reason(
    tmp_path: Path,
) -> None:
    """Not silently the nominal pose: exit 2, naming the file and the field."""
    skewed = T_TRUE.reshape(-1).tolist()
    skewed[0] *= 1.1
    (tmp_path / "cal.toml").write_text(
        store.to_toml(
            store.Calibration(
                hand="hand0",
                camera=store.CameraCalibration(
                    made=store.now_iso(), serial="", T_hand_camera=skewed,
                    reprojection_px=0.1, views=3, target=BOARD.describe(),
                ),
            )
        )
    )  # fmt: skip
    params = {"bag": "none.db3", "depth": False}
    pipeline, _ = write_pipeline(
        tmp_path,
        {"cam": {"type": "capture", "on_exit": "stop_all", "params": params}},
        calibration="cal.toml",
    )
    proc = launch(pipeline)
    out, _ = proc.communicate(timeout=60)
    assert "cal.toml: camera.T_hand_camera: T_hand_camera is not a rotation" in out, out
    assert "node cam exited with code 2" in out, out
