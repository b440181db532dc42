"""Seq accounting: which missing seqs are losses, which are intended skips, which are jumps.

Pure logic, no I/O. The recorder feeds it live (from each sample's header) and `beltgrip
info` feeds it from a file (sequence and publish time of each message), so a recording is
judged the same way while it is made and afterwards.

Where a gap in `header.seq` is a loss, and where it is not:

- On a topic whose publisher *numbers its own* messages (camera frames, hand state,
  ground truth, heartbeats, goals), consecutive messages differ by 1. A gap there means
  messages that were published and never reached the recorder: a loss on the bus (a link
  cut, a dropping publisher). It is counted as `seq_gaps` with the stamp span it covers
  (`seq_gap_ns`: from the stamp before the gap to the one after it), so a user reads
  "lost 180 over 2.0 s", not only "lost 180".
- On a topic whose messages *carry the header of the frame they answer* (schemas: "every
  downstream message that derives from a frame copies its header"), the seq is the
  frame's. Perception subscribes to the camera with keep-latest (it skips, on purpose, a
  frame a newer one has overtaken, and counts it as `superseded:camera.color` in its
  NodeStatus), draws the overlay on every n-th frame only, and the controller answers
  observations. A gap there is a frame that node did not answer: intended, or a frame lost
  before it, which is already counted on the camera topic itself. It is counted apart,
  as `seq_skipped`, never as a loss, so a healthy real-time run with keep-latest is not
  reported as losing data. (A copied-header message lost between its node and the
  recorder is indistinguishable by seq from a skip; these topics are DROP, like the
  camera (schemas/topics.py), and what drops them, the recorder's face stalled or its
  link full, drops the far larger camera frames on that face too, counted there.)
  Which topics copy the header is the topic table's `copies_header`.
- A forward jump no real gap explains (more than `MAX_SEQ_GAP` missing, or a stamp going
  back while the seq goes forward) is a source that restarted with another counter, or a
  forged header: counted once as `seq_jumps`, not as 9e18 losses, and counting goes on
  from the new seq (so the genuine messages after a forged one count normally again).
- A seq at or below the last one (a repeated frame 0 of the simulator's handshake, a
  controller hold that repeats its last header, a source that restarted at 0) is
  `seq_backwards`, not a loss either.

Every counter saturates at `COUNTER_MAX` (int64): they travel in NodeStatus counters
(msgpack) and JSON metadata, and no input may make one overflow the wire format.
"""

from __future__ import annotations

from dataclasses import dataclass

from beltgrip.schemas import topics

# The widest integer every reader of our counters takes: msgpack's signed int64 (our
# NodeStatus counters are signed), JSON readers that use int64 or doubles for integers.
COUNTER_MAX = 2**63 - 1

# The largest forward seq step still read as messages lost on the way: 2**20 is over 3 h of
# a 90 fps camera. A recorder that was running saw the topic before and after the gap, so
# a longer silence with an unbroken counter is not a plausible loss; a forged or reset seq
# is, and counting it as a loss would swamp every real one.
MAX_SEQ_GAP = 2**20


def seq_is_copied(topic_name: str) -> bool:
    """True for a topic whose seq is another topic's (gaps are skips, not losses): the
    topic table's `copies_header` (schemas/topics.py)."""
    t = topics.TOPICS.get(topic_name)
    return t is not None and t.copies_header


def saturating_add(a: int, b: int) -> int:
    """a + b, held at COUNTER_MAX (counters only grow; b >= 0)."""
    return min(COUNTER_MAX, a + b)


@dataclass
class SeqCount:
    """The seq accounting of one channel; `count_seq` takes one message at a time.

    The field names are the ones in the `beltgrip.stop` metadata's counts (recordings made
    before `seq_gap_ns`, `seq_skipped` and `seq_jumps` existed simply lack them)."""

    seq_gaps: int = 0  # missing seqs on a self-numbered topic: lost on the bus
    seq_gap_ns: int = 0  # total stamp span of those gaps
    seq_gap_max_ns: int = 0  # the longest one
    seq_skipped: int = 0  # missing seqs on a copied-header topic: not answered, intended
    seq_jumps: int = 0  # forward steps no loss explains: a reset source or a forgery
    seq_backwards: int = 0  # at or below the last seq: repeats, restarts
    first_seq: int = -1
    last_seq: int = -1
    last_stamp_ns: int = 0

    def count_seq(self, seq: int, stamp_ns: int, copied: bool = False) -> None:
        """Account for the next message's seq and stamp (`copied`: seq_is_copied)."""
        if self.last_seq < 0:
            self.first_seq = self.last_seq = seq
            self.last_stamp_ns = stamp_ns
            return
        missing = seq - self.last_seq - 1
        if seq <= self.last_seq:
            self.seq_backwards = saturating_add(self.seq_backwards, 1)
        elif missing == 0:
            pass
        elif missing > MAX_SEQ_GAP or stamp_ns < self.last_stamp_ns:
            self.seq_jumps = saturating_add(self.seq_jumps, 1)
        elif copied:
            self.seq_skipped = saturating_add(self.seq_skipped, missing)
        else:
            span = stamp_ns - self.last_stamp_ns
            self.seq_gaps = saturating_add(self.seq_gaps, missing)
            self.seq_gap_ns = saturating_add(self.seq_gap_ns, span)
            self.seq_gap_max_ns = max(self.seq_gap_max_ns, span)
        self.last_seq = seq
        self.last_stamp_ns = stamp_ns

    @property
    def seq_gap_s(self) -> float:
        return self.seq_gap_ns / 1e9
