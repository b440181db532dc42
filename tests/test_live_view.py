"""The live view's conversions (beltgrip/live/), without a bus or a socket: what each
Foxglove message holds, that it validates against the schema its channel advertises, and
which annotations go out with which image."""

from __future__ import annotations

import json
import math

import jsonschema
import msgspec
import pytest
from live_data import run

from beltgrip.hand import load_hand
from beltgrip.live.primitives import rgba
from beltgrip.live.view import CHANNELS, LiveView, Pairing, ViewMessage
from beltgrip.perception import overlay as ov
from beltgrip.schemas.messages import ObjectObservation


def _view_of_run() -> tuple[LiveView, list[ViewMessage]]:
    info, frames = run()
    view = LiveView(load_hand())
    out = view.feed("camera.info", info)
    for f in frames:
        img = view.image(f.image)
        assert img is not None
        out.append(img)
        for topic, msg in f.messages():
            out += view.feed(topic, msg)
        scene = view.scene()
        assert scene is not None
        out.append(scene)
    return view, out


def test_every_view_message_validates_against_its_channels_schema() -> None:
    _, out = _view_of_run()
    assert {m.channel for m in out} == set(CHANNELS)
    for m in out:
        schema = CHANNELS[m.channel].schema
        doc = json.loads(m.payload)
        jsonschema.validate(doc, schema)
        assert set(doc) == set(schema["properties"]), m.channel  # every field, no other


def test_the_annotations_are_the_observations_fig8_in_the_videos_colours() -> None:
    """Contacts, next contacts and centroid are circles at the observation's pixels
    (shifted by half a pixel: Foxglove's origin is a pixel's corner, OpenCV's its
    centre), in the overlay's colours; contour and hull are closed lines through the
    observation's points; the caption is the overlay's."""
    info, frames = run()
    view = LiveView(load_hand())
    view.feed("camera.info", info)
    view.feed("control.state", frames[0].ctrl)
    obs = frames[1].obs
    assert obs.found and obs.marker_found
    (ann_msg, _) = view.feed("perception.object", obs)
    ann = json.loads(ann_msg.payload)

    def at(p: tuple[float, float]) -> dict[str, float]:
        return {"x": p[0] + 0.5, "y": p[1] + 0.5}  # Foxglove: origin at the pixel corner

    circles = {(c["position"]["x"], c["position"]["y"]): c for c in ann["circles"]}
    for p, fill in (
        (obs.contact_left_px, ov.BLUE),
        (obs.contact_right_px, ov.PINK),
        (obs.centroid_px, ov.YELLOW),
    ):
        c = circles[tuple(at(p).values())]
        assert c["fill_color"] == rgba(fill)
    for p, outline in ((obs.next_left_px, ov.BLUE), (obs.next_right_px, ov.PINK)):
        c = circles[tuple(at(p).values())]
        assert c["outline_color"] == rgba(outline) and c["fill_color"]["a"] == 0
    by_colour = {}
    for pts in ann["points"]:
        c = pts["outline_color"]
        by_colour.setdefault((c["r"], c["g"], c["b"]), []).append(pts)
    key = lambda bgr: tuple(rgba(bgr)[k] for k in "rgb")  # noqa: E731
    (contour,) = by_colour[key(ov.PALE_BLUE)]
    assert contour["type"] == 2 and contour["points"] == [at(p) for p in obs.contour_px]
    (hull,) = by_colour[key(ov.GREEN)]
    assert hull["points"] == [at(p) for p in obs.hull_px]
    assert len(by_colour[key(ov.ORANGE)]) == 4  # an arc and its two lines per contact
    (marker,) = by_colour[key(ov.YELLOW)]
    assert marker["points"] == [at(obs.centroid_px), at(obs.marker_px)]
    # the prediction: a closed magenta contour and crosses (eq. 3, projected)
    assert len(by_colour[key(ov.MAGENTA)]) == 2
    assert ann["timestamp"] == {"sec": 0, "nsec": obs.header.stamp_ns}
    fig8 = ov.Fig8()
    fig8.observe(obs)
    assert [t["text"] for t in ann["texts"]] == [t for t, _ in fig8.lines(obs, frames[0].ctrl)]


def test_a_frame_not_found_gets_its_reason_and_nothing_else() -> None:
    view = LiveView(load_hand())
    _, frames = run()
    lost = ObjectObservation(header=frames[0].obs.header, found=False, reason="no object")
    ann = json.loads(view.feed("perception.object", lost)[0].payload)
    assert ann["circles"] == [] and ann["points"] == []
    assert [t["text"] for t in ann["texts"]] == ["no object"]
    assert ann["texts"][0]["text_color"] == rgba(ov.RED)


def test_the_signals_are_the_messages_values() -> None:
    view, out = _view_of_run()
    _, frames = run()
    hand = [json.loads(m.payload) for m in out if m.channel == "hand"]
    assert [h["width_mm"] for h in hand] == pytest.approx(
        [f.state.finger_pos_mm.right - f.state.finger_pos_mm.left for f in frames]
    )
    assert [h["belt_left_mm_s"] for h in hand] == [f.state.belt_vel_mm_s.left for f in frames]
    cmd = [json.loads(m.payload) for m in out if m.channel == "command"]
    assert [c["belt_right_mm_s"] for c in cmd] == [f.cmd.belt_vel_mm_s.right for f in frames]
    # turned since the first measurement, each source from its own start
    truth = [json.loads(m.payload)["turned_deg"] for m in out if m.channel == "truth"]
    assert truth == pytest.approx([5.0 * k for k in range(len(frames))])
    seen = [json.loads(m.payload) for m in out if m.channel == "perception"]
    assert seen[0]["turned_deg"] == 0.0
    assert seen[-1]["turned_deg"] == pytest.approx(
        math.degrees(frames[-1].obs.theta_rad - frames[0].obs.theta_rad)
    )
    ctl = [json.loads(m.payload) for m in out if m.channel == "controller"]
    assert [c["phase"] for c in ctl][-2:] == ["rotating", "goal_reached"]
    assert [c["phase_index"] for c in ctl][-2:] == [0, 1]


def test_the_scene_puts_the_belts_at_the_fingers_and_the_outline_in_mm() -> None:
    view, out = _view_of_run()
    _, frames = run()
    scene = json.loads([m for m in out if m.channel == "scene"][-1].payload)
    hand, obj = scene["entities"]
    assert hand["id"] == "hand" and obj["id"] == "object" and hand["frame_id"] == "hand"
    t = load_hand().geometry.belt_thickness_mm
    belt_x = sorted(line["points"][0]["x"] for line in hand["lines"])
    s = frames[-1].state.finger_pos_mm
    assert belt_x == pytest.approx([s.left - t / 2, s.right + t / 2])
    assert len(hand["arrows"]) == 2  # both belts move
    outline = obj["lines"][0]["points"]
    flat = [v for p in outline for v in (p["x"], p["y"])]
    assert flat == pytest.approx([v for p in frames[-1].obs.contour_mm for v in p])


def test_unwanted_channels_are_not_made_but_the_view_keeps_count() -> None:
    """A channel nobody subscribes to is not converted, yet the turned angle still
    counts from the run's first frame once someone does."""
    _, frames = run()
    view = LiveView(load_hand())
    assert view.feed("perception.object", frames[0].obs, wanted=()) == []
    (sig,) = view.feed("perception.object", frames[3].obs, wanted=("perception",))
    turned = json.loads(sig.payload)["turned_deg"]
    assert turned == pytest.approx(math.degrees(frames[3].obs.theta_rad - frames[0].obs.theta_rad))


def test_annotations_go_out_with_their_image_only_once_in_either_order() -> None:
    _, frames = run()
    p = Pairing(keep=4)

    def obs(seq: int) -> ObjectObservation:
        h = msgspec.structs.replace(frames[0].obs.header, seq=seq)
        return msgspec.structs.replace(frames[0].obs, header=h)

    assert p.image_chosen(1) is None
    assert p.observation(obs(1))  # image first: annotate now
    assert not p.observation(obs(1))  # once
    assert not p.observation(obs(2))  # no image (yet): held
    assert p.image_chosen(2) == obs(2)  # the observation first: annotate it now
    for seq in range(10, 20):  # frames never chosen: held, bounded
        p.observation(obs(seq))
    assert p.image_chosen(10) is None and p.image_chosen(19) == obs(19)
    p.image_chosen(30)
    p.image_dropped(30)  # replaced before it was encoded: no annotation either
    assert not p.observation(obs(30))


def test_a_belt_bends_in_where_the_object_presses_it() -> None:
    """The scene's belt runs straight at the finger's (undeflected) surface, and through
    the contact when the object has pressed the rubber back, never beyond its room."""
    from beltgrip.live.scene import _belt_run

    left, top, bottom = -15.0, -12.5, -69.5
    assert _belt_run(left, -1.0, bottom, top, (-13.0, -40.0), 7.0) == [
        (left, top),
        (left, bottom),
    ]  # the contact in front of the belt: not pressed
    assert _belt_run(left, -1.0, bottom, top, (-17.0, -40.0), 7.0) == [
        (left, top),
        (-17.0, -40.0),
        (left, bottom),
    ]
    assert len(_belt_run(left, -1.0, bottom, top, (-30.0, -40.0), 7.0)) == 2  # beyond the room
    assert len(_belt_run(15.0, 1.0, bottom, top, (17.0, -40.0), 7.0)) == 3  # the right belt
