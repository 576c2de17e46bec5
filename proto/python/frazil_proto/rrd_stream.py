"""The framing of a Rerun stream (.rrd), as far as Frazil relies on it: defined once here,
for the recorder that writes recordings (viewer/frazil_viewer/rrd_file.py), the service that
streams them and joins a study's into one (service/frazil_service/follow.py), and the client
that hands whole messages to rerun's notebook widget (client/frazil_client/live.py). The
client installs without frazil_proto: its frazil_api/rrd_stream.py is a git symlink to this
file (the wheel holds a copy), so there is one source. Standard library only.

The framing of rerun 0.46 (crates/store/re_log_encoding/src/rrd/frames.rs and encoder.rs):

    stream header   12 B   "RRF2", the writer's version (4 B), encoding options (4 B)
    message         16 B   kind (u64 LE: 1 SetStoreInfo, 2 ArrowMsg, 3 BlueprintActivation), length (u64 LE)
                     n B   payload
    ...
    End message     16 B   kind 0, length L of the RRD footer (the chunk manifest, protobuf)
                     L B   RRD footer
    stream footer   32 B   RRD footer offset (u64), L (u64), xxh32 (u32), "RRF2", "FOOT", entries (u32) = 1

A prefix that ends at a message boundary, without End message or footers, is a valid stream
that rerun reads front to back (`rerun rrd verify --check-footers=false` accepts it); every
message carries its recording's id, so the messages of several recordings may follow each
other in one stream at message boundaries, under one stream header.
"""
from __future__ import annotations

import struct
from typing import Callable

FOURCC = b"RRF2"
STREAM_HEADER_BYTES = 12
MESSAGE_HEADER_BYTES = 16
KIND_END = 0
MESSAGE_KINDS = (1, 2, 3)          # SetStoreInfo, ArrowMsg, BlueprintActivationCommand
STREAM_FOOTER_BYTES = 32           # one entry (offset, length, crc) + "RRF2" "FOOT" + entry count
FOOTER_ID = b"FOOT"
MESSAGE_HEADER = struct.Struct("<QQ")
FOOTER_ENTRY = struct.Struct("<QQI")


class FramingError(RuntimeError):
    """Bytes that are not the Rerun stream framing Frazil relies on."""


def check_header(data) -> bytes:
    """The stream header at the start of `data`; FramingError if there is none."""
    header = bytes(data[:STREAM_HEADER_BYTES])
    if len(header) < STREAM_HEADER_BYTES or header[:4] != FOURCC:
        raise FramingError(f"no {FOURCC!r} stream header: {header!r}")
    return header


def walk(read_at: Callable[[int, int], bytes], start: int, size: int, strict: bool = True) -> tuple[int, bool]:
    """Walks the messages of a stream of `size` bytes from `start` (just past a stream
    header, or 0 for bare messages), reading only their headers through
    `read_at(offset, n)`; returns (offset just past the last whole message before any End,
    whether an End message follows there). A kind that is not rerun's raises FramingError
    (`strict`), or ends the walk there."""
    pos = start
    while pos + MESSAGE_HEADER_BYTES <= size:
        kind, length = MESSAGE_HEADER.unpack(read_at(pos, MESSAGE_HEADER_BYTES))
        if kind == KIND_END:
            return pos, True
        if kind not in MESSAGE_KINDS:
            if strict:
                raise FramingError(f"message kind {kind} at byte {pos} (rerun's are {MESSAGE_KINDS} and End 0)")
            break
        if pos + MESSAGE_HEADER_BYTES + length > size:
            break
        pos += MESSAGE_HEADER_BYTES + length
    return pos, False


def message_boundary(data, start: int = STREAM_HEADER_BYTES, strict: bool = True) -> tuple[int, bool]:
    """`walk` over bytes in memory."""
    view = memoryview(data)
    return walk(lambda pos, n: view[pos:pos + n], start, len(view), strict)


def whole_length(read_at: Callable[[int, int], bytes], size: int, strict: bool = True) -> int:
    """The bytes of a stream of `size` bytes up to its last whole message or its first End
    message: what a reader can take as a complete, footerless stream. FramingError if it
    does not start with a stream header."""
    check_header(read_at(0, STREAM_HEADER_BYTES))
    return walk(read_at, STREAM_HEADER_BYTES, size, strict)[0]
