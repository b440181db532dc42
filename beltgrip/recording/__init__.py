"""Recording the bus to MCAP and reading it back (issue 7).

- `writer`: `McapWriter` (chunked MCAP, raw bytes in, crash-bounded chunks) and `Recorder`
  (per-topic counts, seq gaps, background writing, file splitting, provenance metadata).
- `accounting`: which missing seqs are losses (with the time they span), which are a
  node's intended skips, which are reset or forged seqs; shared by recorder and `info`.
- `reader`: `McapFile`, a tolerant streamed reader that keeps every complete chunk of a
  truncated or partly corrupted file and reports what it could not read.
- `tools`: `info`, `recover` and `export` (Foxglove JSON/CompressedImage, mp4).
- `replay`: the replayer's schedule (pace, filters, offsets, remap), no Zenoh.
"""
