"""Loss accounting a user can trust (issue 18, items 4c and 5).

- A forged or reset header seq (2^63 - 1) is one seq jump, not 9e18 losses, and no counter
  of the recorder's heartbeat can overflow the wire format.
- A node's intended skipping (perception's keep-latest: its observations, the overlay and
  the controller's answers carry the frames' seqs, with gaps) is counted apart from
  losses; a healthy run is exit 0 in `beltgrip info`.
- A real loss on a self-numbered topic is counted with the time its gap spans.

The recorder is fed the bytes a bus would deliver (the recorder node only forwards them).
"""

from __future__ import annotations

from pathlib import Path

from msgspec.structs import replace
from test_recording_data import command, hand_state, image

from beltgrip.cli import main as cli
from beltgrip.nodes.recorder import status_counters, status_gauges
from beltgrip.recording.accounting import COUNTER_MAX, MAX_SEQ_GAP, SeqCount
from beltgrip.recording.recorder import Recorder
from beltgrip.recording.tools import channel_losses, info
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import (
    ControllerState,
    HandState,
    Header,
    NodeStatus,
    ObjectObservation,
)

FORGED = 2**63 - 1
T0 = 1_700_000_000_000_000_000


def _record(path: Path, msgs: list[tuple[str, bytes]]) -> Recorder:
    rec = Recorder(path)
    for k, (key, data) in enumerate(msgs):
        rec.receive(key, data, T0 + k * 1000)
    return rec


def observation(seq: int) -> bytes:
    return encode(
        ObjectObservation(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq, frame_id="cam"),
            found=False,
            reason="test",
        )
    )


def controller_state(seq: int) -> bytes:
    return encode(
        ControllerState(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq),
            method="proposed",
            phase="rotating",
        )
    )


def node_status(
    node: str, seq: int, counters: dict[str, int], gauges: dict[str, float] | None = None
) -> bytes:
    return encode(
        NodeStatus(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq, frame_id=node),
            node=node,
            state="running",
            counters=counters,
            gauges=gauges or {},
        )
    )


def test_a_forged_huge_seq_is_a_jump_and_the_heartbeat_still_serializes(tmp_path: Path) -> None:
    """Three forged hand states among genuine ones: before, each added ~2^63 seq gaps, the
    sum passed 2^64 and the recorder's NodeStatus could no longer be encoded."""
    key = topics.key("hand.state")
    seqs = [0, 1, 2, FORGED, 3, 4, FORGED, 5, FORGED, 6, 7]
    msgs, last = [], 0
    for s in seqs:
        if s == FORGED:  # a genuine message, its seq forged: the stamp stays plausible
            genuine = decode(HandState, hand_state(last))
            msgs.append(
                (key, encode(replace(genuine, header=Header(FORGED, genuine.header.stamp_ns))))
            )
        else:
            msgs.append((key, hand_state(s)))
            last = s
    rec = _record(tmp_path / "forged.mcap", msgs)
    summary = rec.close()
    st = summary.stats[key]
    assert (st.seq_gaps, st.seq_jumps, st.lost_at_close) == (0, 3, 0), st
    assert "no losses" in summary.lines()
    counters = status_counters(summary.stats)
    assert all(0 <= v <= COUNTER_MAX for v in counters.values()), counters
    beat = NodeStatus(
        header=Header(seq=1, stamp_ns=1),
        node="recorder",
        state="running",
        counters=counters,
        gauges=status_gauges(summary.stats),
    )
    assert decode(NodeStatus, encode(beat)) == beat  # what failed: OverflowError in encode
    rep = info(tmp_path / "forged.mcap")
    assert rep.losses == 0 and rep.to_dict()["seq_jumps"] == 3, rep.to_dict()
    assert cli(["info", str(tmp_path / "forged.mcap")]) == 0


def test_no_seq_counter_passes_the_wire_formats_int64() -> None:
    """However many gaps (each a plausible size) add up, a counter stops at int64's max."""
    c = SeqCount(seq_gaps=COUNTER_MAX - 1, seq_gap_ns=COUNTER_MAX - 1, first_seq=0, last_seq=0)
    c.count_seq(MAX_SEQ_GAP + 1, 10**18)
    assert (c.seq_gaps, c.seq_gap_ns) == (COUNTER_MAX, COUNTER_MAX)
    c.seq_jumps = COUNTER_MAX
    c.count_seq(FORGED, 10**18)
    assert c.seq_jumps == COUNTER_MAX


def _keep_latest_session() -> tuple[list[tuple[str, bytes]], list[int]]:
    """Every camera frame arrives; perception answers only some (keep-latest), and its
    observation, the controller's command and state carry those frames' seqs."""
    answered = [0, 1, 3, 4, 7, 8, 9]  # 2, 5, 6 superseded by newer frames
    out: list[tuple[str, bytes]] = []
    for s in range(10):
        out.append((topics.key("hand.state"), hand_state(s)))
        out.append((topics.key("camera.color"), image(s)))
        if s in answered:
            out.append((topics.key("perception.object"), observation(s)))
            out.append((topics.key("control.command"), command(s)))
            out.append((topics.key("control.state"), controller_state(s)))
    status_key = topics.key("node.status", node="perception")
    out.append((status_key, node_status("perception", 1, {"superseded:camera.color": 3})))
    return out, answered


def test_keep_latest_skipping_is_counted_apart_from_losses(tmp_path: Path, capsys) -> None:
    path = tmp_path / "healthy.mcap"
    msgs, _ = _keep_latest_session()
    summary = _record(path, msgs).close()
    for t in ("perception.object", "control.command", "control.state"):
        st = summary.stats[topics.key(t)]
        assert (st.seq_gaps, st.seq_skipped, st.lost_at_close) == (0, 3, 0), (t, st)
    assert "no losses" in summary.lines(), summary.lines()
    assert not any(c.startswith("lost:") and v for c, v in status_counters(summary.stats).items())
    rep = info(path)
    assert rep.losses == 0, rep.to_dict()["losses_by_key"]
    assert rep.to_dict()["skipped"] == 9
    assert rep.superseded == {"perception": {"camera.color": 3}}
    capsys.readouterr()
    assert cli(["info", str(path)]) == 0  # was 3: a healthy run reported as losing data
    out = capsys.readouterr().out
    assert "losses:    0 (none)" in out and "superseded: perception skipped 3 camera.color" in out


def test_info_says_whether_the_simulated_world_kept_real_time(tmp_path: Path, capsys) -> None:
    """A real-time simulator's last recorded status decides: one that fell behind is
    reported with its figures and what they mean for the latencies; one that kept real
    time says so; a lock-step one (no real-time factor) and other nodes say nothing. The
    timing is no loss: the exit status stays 0."""
    behind = {"published:sim.truth": 499, "late_frames": 24, "slips": 15, "slipped_us": 350_000}
    rtf = "real_time_factor"

    def status(node: str, seq: int, counters: dict[str, int], gauges: dict) -> tuple[str, bytes]:
        return topics.key("node.status", node=node), node_status(node, seq, counters, gauges)

    msgs = [
        (topics.key("camera.color"), image(0)),
        status("hil", 1, {"slips": 1}, {rtf: 0.99}),
        status("hil", 2, behind, {rtf: 0.971}),  # the last one counts
        status("sim", 1, {"published:sim.truth": 40}, {rtf: 1.0}),
        status("lockstep", 1, {"published:sim.truth": 9}, {}),
        status("perception", 1, {}, {}),
    ]
    path = tmp_path / "hil.mcap"
    _record(path, msgs).close()
    rep = info(path)
    assert set(rep.worlds) == {"hil", "sim"}
    world = rep.to_dict()["simulated_world"]
    assert world["hil"] == {
        "frames_published": 499, "late_frames": 24, "slips": 15, "slipped_s": 0.35,
        "real_time_factor": 0.971, "kept_real_time": False,
    }  # fmt: skip
    assert world["sim"]["kept_real_time"] is True
    capsys.readouterr()
    assert cli(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert (
        "world:     hil: the simulated world fell behind real time: 24 of 499 frames more than"
        " a period late, slowed 0.35 s in 15 slips (real-time factor 0.971)"
    ) in out, out
    assert "and the run's latencies include that lateness" in out
    kept = "the simulated world kept real time (40 frames, real-time factor 1.000)"
    assert f"world:     sim: {kept}" in out
    worlds = [ln for ln in out.splitlines() if ln.startswith("world:")]
    assert len(worlds) == 2, worlds  # not the lock-step simulator, not perception
    # a status made before the node's last one but received after it: the newer (by the
    # status's own stamp) is the run's, not the one received last
    late = tmp_path / "reordered.mcap"
    _record(late, msgs[:3] + [status("hil", 1, {"slips": 1}, {rtf: 0.99})]).close()
    assert info(late).worlds["hil"].real_time_factor == 0.971


def test_a_recording_from_before_the_distinction_reads_copied_seq_gaps_as_skips() -> None:
    old = {"topic": "perception.object", "received": 7, "written": 7, "seq_gaps": 3}
    assert (channel_losses(None, old).lost, channel_losses(None, old).skipped) == (0, 3)
    cam = {"topic": "camera.color", "received": 7, "written": 7, "seq_gaps": 3}
    assert channel_losses(None, cam).lost == 3


def test_a_lost_run_of_frames_is_counted_with_the_time_it_spans(tmp_path: Path, capsys) -> None:
    """Frames 5, 6, 7 never arrive (a link cut): lost 3 over the 4 ms between the stamps
    of frames 4 and 8 (1 ms apart each); what perception did not answer is not counted
    again as a loss."""
    path = tmp_path / "cut.mcap"
    msgs = []
    for s in [0, 1, 2, 3, 4, 8, 9]:
        msgs.append((topics.key("camera.color"), image(s)))
        msgs.append((topics.key("perception.object"), observation(s)))
    summary = _record(path, msgs).close()
    key = topics.key("camera.color")
    st = summary.stats[key]
    assert (st.seq_gaps, st.seq_gap_ns, st.lost_at_close) == (3, 4_000_000, 3), st
    assert summary.stats[topics.key("perception.object")].lost_at_close == 0
    assert status_counters(summary.stats)[f"lost:{key}"] == 3
    assert status_gauges(summary.stats) == {f"lost_s:{key}": 0.004}
    assert any("3 missing on the bus over 0.004 s" in line for line in summary.lines())
    rep = info(path)
    lo = rep.channel_losses()[key]
    assert (rep.losses, lo.lost, lo.lost_s) == (3, 3, 0.004)
    capsys.readouterr()
    assert cli(["info", str(path)]) == 3
    assert "3 lost on the bus over 0.004 s" in capsys.readouterr().out
