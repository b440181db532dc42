"""The overlay (perception/overlay.py) as a viewer sees it: captions drawn once, a legend
in the frame, theta counted from the start, and the exported video H.264 (issue 19)."""

from __future__ import annotations

import math
from pathlib import Path

import av
import cv2
import msgspec
import numpy as np
import pytest

from beltgrip.cli import main as cli
from beltgrip.hand import load_hand
from beltgrip.perception import overlay as ov
from beltgrip.perception import synthetic as syn
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.recording.recorder import Recorder
from beltgrip.schemas import topics
from beltgrip.schemas.codec import encode
from beltgrip.schemas.messages import Header

HAND = load_hand()
GREY = 128


def _ink(a: np.ndarray) -> np.ndarray:
    """The text's pixels, cropped to their bounding box."""
    m = a.max(axis=2) > max(ov.PANEL) + 8
    ys, xs = np.nonzero(m)
    return m[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]


def test_a_caption_is_its_text_drawn_once_on_a_dark_panel() -> None:
    """Drawn twice (a thick outline under a thin fill) the two copies drift apart where
    the font's advance depends on the thickness (OpenCV 5): every pixel of the caption is
    then either the panel or that one rendering of the text, whatever the version."""
    text = "turned  +359.1 deg from start   beta_l  12.3  beta_r   4.5 deg"
    img = np.full((60, 600, 3), GREY, np.uint8)
    ov.caption(img, [(text, ov.WHITE)], (4, 4))
    box = np.any(img != GREY, axis=2)
    ys, xs = np.nonzero(box)
    region = img[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1].astype(int)
    assert np.all(region >= min(ov.PANEL))  # no black outline
    assert np.all(region[..., 0] == region[..., 2])  # panel and white blend only: grey
    once = np.full((60, 600, 3), ov.PANEL, np.uint8)
    cv2.putText(once, text, (10, 30), ov.FONT, 0.5, ov.WHITE, 1, cv2.LINE_AA)
    assert np.array_equal(_ink(region.astype(np.uint8)), _ink(once))


def test_the_overlay_has_a_legend_in_the_scene_colours() -> None:
    d = syn.draw(HAND, syn.square(), theta=0.3)
    p = Perception(PerceptionParams(), HAND)
    o = p.step(d.image, d.info)
    frame = np.frombuffer(d.image.data, np.uint8).reshape(480, 848, 3)
    img = ov.Fig8().draw(frame, o)
    corner = img[300:, :260]  # the legend's lower left corner, left of the belts
    assert np.mean(np.all(corner == ov.PANEL, axis=2)) > 0.3
    for colour in (ov.PALE_BLUE, ov.GREEN, ov.BLUE, ov.PINK, ov.ORANGE, ov.YELLOW, ov.MAGENTA):
        near = np.abs(corner.astype(int) - colour).max(axis=2) <= 40  # anti-aliased
        assert near.sum() >= 8, colour
    assert np.array_equal(ov.Fig8().draw(frame[:40, :40], o).shape, (40, 40, 3))  # too small


def test_theta_is_shown_as_turned_since_the_first_frame() -> None:
    """As the summary and the plot count it, not the camera's raw angle."""
    p = Perception(PerceptionParams(), HAND)
    f = ov.Fig8()
    for k, turned in enumerate((0.0, 45.0, 90.0)):
        d = syn.draw(HAND, syn.square(), theta=0.3 + math.radians(turned))
        o = p.step(d.image, d.info)
        f.draw(np.frombuffer(d.image.data, np.uint8).reshape(480, 848, 3), o)
        first = f.lines(o)[0][0]
        assert first.startswith("turned") and "from start" in first
        assert float(first.split()[1]) == pytest.approx(turned, abs=0.5), (k, first)


def _overlay_free_recording(path: Path, n: int) -> Path:
    """Camera frames and observations as the reference sessions record them (no
    perception.overlay topic): the exporter draws them with the overlay's drawer."""
    r = Recorder(path)
    p = Perception(PerceptionParams(), HAND)
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        d = syn.draw(HAND, syn.square(), theta=0.3 + 0.05 * i)
        img = msgspec.structs.replace(d.image, header=Header(seq=i, stamp_ns=t0 + i * 20_000_000))
        o = p.step(img, d.info)
        r.receive(topics.key("camera.color"), encode(img), img.header.stamp_ns)
        r.receive(topics.key("perception.object"), encode(o), img.header.stamp_ns + 1)
    r.close()
    return path


def test_the_exported_video_is_h264_with_the_overlay(tmp_path: Path) -> None:
    """H.264 (read back from the file), which browsers and previews play; mp4v is not."""
    src = _overlay_free_recording(tmp_path / "s.mcap", 6)
    dst = tmp_path / "camera.mp4"
    assert cli(["export", str(src), str(dst), "--format", "mp4"]) == 0
    with av.open(str(dst)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264"
        assert (s.width, s.height) == (848, 480) and s.average_rate == 50
        frames = [fr.to_ndarray(format="bgr24") for fr in c.decode(video=0)]
    assert len(frames) == 6
    legend = frames[-1][300:, :260].astype(int)
    assert np.mean(np.all(np.abs(legend - ov.PANEL) < 12, axis=2)) > 0.3  # lossy codec


def test_an_odd_sized_frame_is_padded_to_even(tmp_path: Path) -> None:
    """yuv420p halves the chroma resolution: x264 refuses odd sizes."""
    r = Recorder(tmp_path / "odd.mcap")
    for i in range(3):
        img = syn.draw(HAND, syn.square()).image
        a = np.frombuffer(img.data, np.uint8).reshape(480, 848, 3)[:101, :201]
        odd = msgspec.structs.replace(
            img,
            header=Header(seq=i, stamp_ns=i * 10**8),
            width=201,
            height=101,
            step=603,
            data=np.ascontiguousarray(a).tobytes(),
        )
        r.receive(topics.key("camera.color"), encode(odd), i * 10**8)
    r.close()
    assert (
        cli(["export", str(tmp_path / "odd.mcap"), str(tmp_path / "o.mp4"), "--format", "mp4"]) == 0
    )
    with av.open(str(tmp_path / "o.mp4")) as c:
        assert (c.streams.video[0].width, c.streams.video[0].height) == (202, 102)
