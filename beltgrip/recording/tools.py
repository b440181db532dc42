"""The offline tools on recordings: info, recover, export (Foxglove, mp4).

All take paths and return plain data (dicts, reports) so the CLI verbs and tests share
them; errors are `RecordingError` naming the file and the cause.
"""

from __future__ import annotations

import base64
import json
import statistics
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.recording.reader import (
    ChannelInfo,
    McapFile,
    RecordedMessage,
    RecordingError,
    TopicFilter,
    open_recording,
)
from beltgrip.recording.writer import (
    META_START,
    META_STOP,
    McapWriter,
    WriterOptions,
    wall_time_iso,
)
from beltgrip.schemas.codec import MessageError, decode
from beltgrip.schemas.messages import ALL_MESSAGES, Image, Message, ObjectObservation

MESSAGE_TYPES: dict[str, type[Message]] = {c.schema_name(): c for c in ALL_MESSAGES}


def message_type(ch: ChannelInfo) -> type[Message] | None:
    """The project type of a channel, from its schema name (`beltgrip.Image.v1`)."""
    return MESSAGE_TYPES.get(ch.schema_name)


def decode_recorded(m: RecordedMessage) -> Message:
    """Decode a recorded message with its channel's type; MessageError if it is not one."""
    cls = message_type(m.channel)
    if cls is None:
        raise MessageError(m.channel.topic, f"no known type for schema {m.channel.schema_name!r}")
    return decode(cls, m.data, where=m.channel.topic)


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


@dataclass
class ChannelSummary:
    key: str
    topic: str
    type: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0
    seq_gaps: int = 0
    seq_backwards: int = 0
    _last_seq: int = -1

    @property
    def rate_hz(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class InfoReport:
    path: str
    size: int
    channels: dict[str, ChannelSummary] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    complete: bool = False
    clean_stop: bool = False
    problems: list[str] = field(default_factory=list)
    chunks_ok: int = 0
    chunks_bad: int = 0
    bytes_unreadable: int = 0
    recorder_counts: dict[str, dict[str, int]] = field(default_factory=dict)
    start_meta: dict[str, str] = field(default_factory=dict)
    stop_meta: dict[str, str] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.end_ns else 0.0

    @property
    def losses(self) -> int:
        """The recorder's own count (received - written + upstream seq gaps) when the file
        has it; else (a crashed recorder) the seq gaps seen in the file's messages."""
        if self.recorder_counts:
            return sum(
                max(0, c.get("received", 0) - c.get("written", 0)) + c.get("seq_gaps", 0)
                for c in self.recorder_counts.values()
            )
        return sum(c.seq_gaps for c in self.channels.values())

    @property
    def damaged(self) -> bool:
        return bool(not self.complete or self.chunks_bad or self.problems)

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "size_bytes": self.size,
            "duration_s": self.duration_s,
            "start": wall_time_iso(self.start_ns) if self.start_ns else "",
            "complete": self.complete,
            "clean_stop": self.clean_stop,
            "damaged": self.damaged,
            "losses": self.losses,
            "chunks_ok": self.chunks_ok,
            "chunks_bad": self.chunks_bad,
            "bytes_unreadable": self.bytes_unreadable,
            "problems": self.problems,
            "channels": {
                k: {
                    "topic": c.topic,
                    "type": c.type,
                    "count": c.count,
                    "bytes": c.bytes,
                    "rate_hz": round(c.rate_hz, 3),
                    "seq_gaps": c.seq_gaps,
                    "seq_backwards": c.seq_backwards,
                }
                for k, c in sorted(self.channels.items())
            },
            "recorder_counts": self.recorder_counts,
            "git_revision": self.start_meta.get("git_revision", ""),
            "project_version": self.start_meta.get("project_version", ""),
        }

    def text(self) -> str:
        lines = [
            f"file:      {self.path} ({self.size / 1e6:.2f} MB)",
            f"duration:  {self.duration_s:.3f} s"
            + (f" from {wall_time_iso(self.start_ns)}" if self.start_ns else ""),
            f"state:     {'complete' if self.complete else 'INCOMPLETE (no footer)'}, "
            f"{'closed cleanly' if self.clean_stop else 'recorder did NOT close cleanly'}",
        ]
        if self.start_meta:
            lines.append(
                f"recorded:  beltgrip {self.start_meta.get('project_version', '?')} "
                f"rev {self.start_meta.get('git_revision', '?')}, "
                f"pipeline {self.start_meta.get('pipeline_file') or '-'}"
            )
        lines.append(
            f"{'key':<30} {'type':<28} {'count':>7} {'rate Hz':>8} {'MB':>8} {'gaps':>5} "
            f"{'lost':>5}"
        )
        for k, c in sorted(self.channels.items()):
            rc = self.recorder_counts.get(k, {})
            lost = max(0, rc.get("received", 0) - rc.get("written", 0))
            lines.append(
                f"{k:<30} {c.type:<28} {c.count:>7} {c.rate_hz:>8.2f} {c.bytes / 1e6:>8.2f} "
                f"{c.seq_gaps:>5} {lost:>5}"
            )
        for k, rc in sorted(self.recorder_counts.items()):
            if k not in self.channels:
                lines.append(f"{k:<30} {'(no message written)':<28} received {rc.get('received')}")
        lines.append(
            f"chunks:    {self.chunks_ok} readable, {self.chunks_bad} unreadable, "
            f"{self.bytes_unreadable} bytes unreadable"
        )
        lines.append(f"losses:    {self.losses}" + ("" if self.losses else " (none)"))
        for p in self.problems:
            lines.append(f"problem:   {p}")
        if self.damaged:
            lines.append(f"hint:      `beltgrip recover {self.path} OUT.mcap` keeps what is read")
        return "\n".join(lines)


def info(path: str | Path) -> InfoReport:
    """Scan a whole file: per-channel counts, rates, bytes and seq gaps measured from the
    messages themselves, plus the recorder's own counts and any damage."""
    with McapFile(path) as f:
        chans: dict[str, ChannelSummary] = {}
        start = end = 0
        for m in f.messages():
            ch = m.channel
            c = chans.get(ch.topic)
            if c is None:
                c = chans[ch.topic] = ChannelSummary(ch.topic, ch.topic_name, ch.schema_name)
                c.first_ns = m.log_time
            c.count += 1
            c.bytes += len(m.data)
            c.first_ns = min(c.first_ns, m.log_time)
            c.last_ns = max(c.last_ns, m.log_time)
            if c._last_seq >= 0:
                if m.sequence > c._last_seq + 1:
                    c.seq_gaps += m.sequence - c._last_seq - 1
                elif m.sequence <= c._last_seq:
                    c.seq_backwards += 1
            c._last_seq = m.sequence
            start = m.log_time if not start else min(start, m.log_time)
            end = max(end, m.log_time)
        rep = f.report
        return InfoReport(
            path=str(path),
            size=f.size,
            channels=chans,
            start_ns=start,
            end_ns=end,
            complete=rep.complete,
            clean_stop=f.clean_stop,
            problems=list(rep.problems),
            chunks_ok=rep.chunks_ok,
            chunks_bad=rep.chunks_bad,
            bytes_unreadable=rep.bytes_unreadable,
            recorder_counts=f.recorded_counts(),
            start_meta=f.meta(META_START) or {},
            stop_meta=f.meta(META_STOP) or {},
        )


# --------------------------------------------------------------------------------------------
# recover
# --------------------------------------------------------------------------------------------


@dataclass
class RecoverReport:
    source: str
    output: str
    messages: dict[str, int]
    last_log_time_ns: int
    source_complete: bool
    source_clean_stop: bool
    chunks_ok: int
    chunks_bad: int
    bytes_unreadable: int
    problems: list[str]

    def text(self) -> str:
        total = sum(self.messages.values())
        lines = [
            f"recovered {total} messages from {self.source} into {self.output}",
            f"source: {'complete' if self.source_complete else 'incomplete (no footer)'}, "
            f"{'closed cleanly' if self.source_clean_stop else 'recorder did not close cleanly'}",
            f"chunks: {self.chunks_ok} kept, {self.chunks_bad} lost; "
            f"{self.bytes_unreadable} bytes unreadable",
        ]
        if self.last_log_time_ns:
            lines.append(f"last message kept: {wall_time_iso(self.last_log_time_ns)}")
        for k, n in sorted(self.messages.items()):
            lines.append(f"  {k:<32} {n:>8}")
        for p in self.problems:
            lines.append(f"lost: {p}")
        return "\n".join(lines)


def recover(
    src: str | Path, dst: str | Path, options: WriterOptions | None = None
) -> RecoverReport:
    """Write a valid, indexed copy of every readable message of `src` to `dst`, with the
    source's metadata and a `beltgrip.recover` record saying what was lost."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise RecordingError(f"{dst}: recover must write a new file, not overwrite its input")
    f = open_recording(src)  # raises when nothing is readable
    try:
        w = McapWriter(dst, options or WriterOptions())
        schema_map: dict[int, int] = {}
        chan_map: dict[int, int] = {}
        counts: dict[str, int] = {}
        last = 0
        meta_done = 0
        try:
            for m in f.messages():
                while meta_done < len(f.metadata):  # keep metadata where it was in time
                    w.add_metadata(*f.metadata[meta_done])
                    meta_done += 1
                ch = m.channel
                cid = chan_map.get(ch.id)
                if cid is None:
                    sid = 0
                    if ch.schema_id:
                        sid = schema_map.get(ch.schema_id, 0)
                        if not sid:
                            sid = w.add_schema(ch.schema_name, ch.schema_encoding, ch.schema_data)
                            schema_map[ch.schema_id] = sid
                    cid = chan_map[ch.id] = w.add_channel(
                        ch.topic, sid, ch.message_encoding, ch.metadata
                    )
                w.add_message(cid, m.log_time, m.publish_time, m.sequence, m.data)
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
                last = max(last, m.log_time)
            rep = f.report
            for name, data in f.metadata[meta_done:]:
                w.add_metadata(name, data)
            report = RecoverReport(
                source=str(src),
                output=str(dst),
                messages=counts,
                last_log_time_ns=last,
                source_complete=rep.complete,
                source_clean_stop=f.clean_stop,
                chunks_ok=rep.chunks_ok,
                chunks_bad=rep.chunks_bad,
                bytes_unreadable=rep.bytes_unreadable,
                problems=list(rep.problems),
            )
            w.add_metadata(
                "beltgrip.recover",
                {
                    "source": str(src),
                    "report": json.dumps(report.__dict__),
                },
            )
        finally:
            w.close()
    finally:
        f.close()
    return report


# --------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------

FOXGLOVE_COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}


def image_to_bgr(img: Image) -> Any:
    """A displayable 8-bit BGR (or mono) array of a project image. Depth (`z16`) becomes
    a colour map over its 1st-99th percentile of non-zero values (0 = no depth stays black),
    since a 16-bit PNG shows as nearly black in most viewers."""
    import cv2
    import numpy as np

    if img.encoding == "bgr8":
        a = np.frombuffer(img.data, np.uint8).reshape(img.height, img.step)
        return a[:, : img.width * 3].reshape(img.height, img.width, 3)
    if img.encoding == "mono8":
        a = np.frombuffer(img.data, np.uint8).reshape(img.height, img.step)
        return a[:, : img.width]
    d = np.frombuffer(img.data, "<u2").reshape(img.height, img.step // 2)[:, : img.width]
    valid = d[d > 0]
    if valid.size == 0:
        return np.zeros((img.height, img.width, 3), np.uint8)
    lo, hi = np.percentile(valid, [1, 99])
    scaled = np.clip((d.astype(np.float32) - lo) / max(hi - lo, 1.0) * 255, 0, 255)
    out = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_TURBO)
    out[d == 0] = 0
    return out


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def export_foxglove(
    src: str | Path,
    dst: str | Path,
    keep: TopicFilter | None = None,
    jpeg_quality: int = 90,
) -> dict[str, int]:
    """A copy Foxglove opens: JSON channels for every message, images as
    `foxglove.CompressedImage` (JPEG). Returns messages written per key."""
    import cv2

    f = open_recording(src)
    counts: dict[str, int] = {}
    try:
        w = McapWriter(dst, WriterOptions(compression="zstd", compression_level=3))
        chan: dict[int, int] = {}
        img_schema = 0
        schemas: dict[str, int] = {}
        json_enc = msgspec.json.Encoder()
        try:
            for m in f.messages(keep):
                ch = m.channel
                cls = message_type(ch)
                try:
                    msg = decode_recorded(m) if cls else None
                except MessageError:
                    continue  # undecodable: it cannot be shown as JSON either
                if ch.id not in chan:
                    if cls is Image:
                        if not img_schema:
                            img_schema = w.add_schema(
                                "foxglove.CompressedImage",
                                "jsonschema",
                                json.dumps(FOXGLOVE_COMPRESSED_IMAGE_SCHEMA).encode(),
                            )
                        sid = img_schema
                    elif cls is not None:
                        sid = schemas.get(ch.schema_name, 0)
                        if not sid:
                            sid = w.add_schema(ch.schema_name, "jsonschema", ch.schema_data)
                            schemas[ch.schema_name] = sid
                    else:
                        sid = 0
                    chan[ch.id] = w.add_channel(ch.topic, sid, "json", ch.metadata)
                if isinstance(msg, Image):
                    ok, jpg = cv2.imencode(
                        ".jpg", image_to_bgr(msg), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
                    )
                    if not ok:
                        continue
                    payload = json.dumps(
                        {
                            "timestamp": _stamp(msg.header.stamp_ns),
                            "frame_id": msg.header.frame_id or "camera",
                            "data": base64.b64encode(jpg.tobytes()).decode(),
                            "format": "jpeg",
                        }
                    ).encode()
                elif msg is not None:
                    payload = json_enc.encode(msg)
                else:
                    continue
                w.add_message(chan[ch.id], m.log_time, m.publish_time, m.sequence, payload)
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
            for name, data in f.metadata:
                w.add_metadata(name, data)
        finally:
            w.close()
    finally:
        f.close()
    return counts


def draw_observation(frame: Any, obs: ObjectObservation) -> Any:
    """A minimal overlay for recordings without `perception.overlay`: contour, hull,
    contact points and centroid from the recorded observation (pixel fields)."""
    import cv2
    import numpy as np

    out = frame.copy() if frame.ndim == 3 else cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if not obs.found:
        cv2.putText(out, f"lost: {obs.reason}", (10, 25), 0, 0.7, (0, 0, 255), 2)
        return out
    for pts, col in ((obs.contour_px, (0, 255, 0)), (obs.hull_px, (255, 128, 0))):
        if pts:
            cv2.polylines(out, [np.array(pts, np.int32).reshape(-1, 1, 2)], True, col, 1)
    for p, col in (
        (obs.contact_left_px, (0, 0, 255)),
        (obs.contact_right_px, (0, 0, 255)),
        (obs.next_left_px, (255, 0, 255)),
        (obs.next_right_px, (255, 0, 255)),
        (obs.centroid_px, (0, 255, 255)),
    ):
        cv2.circle(out, (int(round(p[0])), int(round(p[1]))), 4, col, -1)
    cv2.putText(out, f"theta {obs.theta_rad:+.2f} rad", (10, 25), 0, 0.7, (255, 255, 255), 2)
    return out


def _video_frames(f: McapFile) -> Iterator[tuple[int, Any]]:
    """(stamp_ns, BGR frame): the recorded overlay when there is one, else the camera
    with the recorded observation drawn on it."""
    names = {ch.topic_name for ch in f.channels.values()}
    if "perception.overlay" in names:
        for m in f.messages(TopicFilter(["perception.overlay"])):
            img = decode_recorded(m)
            assert isinstance(img, Image)
            yield img.header.stamp_ns, image_to_bgr(img)
        return
    if "camera.color" not in names:
        raise RecordingError(f"{f.path}: no camera.color or perception.overlay to make a video of")
    obs: dict[int, ObjectObservation] = {}
    pending: list[Image] = []
    for m in f.messages(TopicFilter(["camera.color", "perception.object"])):
        try:
            msg = decode_recorded(m)
        except MessageError:
            continue
        if isinstance(msg, ObjectObservation):
            obs[msg.header.seq] = msg
        elif isinstance(msg, Image):
            pending.append(msg)
        # an observation arrives after its frame: emit frames once their answer is in or
        # a later frame has been answered (then this one never will be)
        while pending and (pending[0].header.seq in obs or len(pending) > 8):
            img = pending.pop(0)
            frame = image_to_bgr(img)
            o = obs.pop(img.header.seq, None)
            yield img.header.stamp_ns, draw_observation(frame, o) if o else frame
    for img in pending:
        o = obs.get(img.header.seq)
        frame = image_to_bgr(img)
        yield img.header.stamp_ns, draw_observation(frame, o) if o else frame


def export_mp4(src: str | Path, dst: str | Path, fps: float | None = None) -> int:
    """The camera with overlay as an mp4 (codec mp4v); fps from the recorded stamps unless
    given. Returns the number of frames written."""
    import cv2

    f = open_recording(src)
    try:
        stamps = [s for s, _ in _iter_stamps(f)]
        if not stamps:
            raise RecordingError(f"{src}: no frames to make a video of")
        if fps is None:
            dts = [b - a for a, b in zip(stamps, stamps[1:], strict=False) if b > a]
            fps = 1e9 / statistics.median(dts) if dts else 30.0
        # mp4's time base is 1/65535 at most; stamps a few ns apart (synthetic data) or
        # hours apart cannot be played back at their own pace anyway
        fps = float(min(max(fps, 1.0), 240.0))
        writer = None
        n = 0
        for _, frame in _video_frames(f):
            if frame.ndim == 2:
                frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            if writer is None:
                h, wd = frame.shape[:2]
                writer = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, (wd, h))
                if not writer.isOpened():
                    raise RecordingError(f"{dst}: OpenCV cannot open an mp4 writer here")
            writer.write(frame)
            n += 1
        if writer is not None:
            writer.release()
        return n
    finally:
        f.close()


def _iter_stamps(f: McapFile) -> Iterator[tuple[int, int]]:
    names = {ch.topic_name for ch in f.channels.values()}
    topic = "perception.overlay" if "perception.overlay" in names else "camera.color"
    for m in f.messages(TopicFilter([topic])):
        yield m.publish_time, m.sequence
