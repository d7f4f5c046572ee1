"""Decoder throughput from a memory buffer: ours vs python-xbee's and digi-xbee's parsers.

Every parser reads the same buffer of small ``0x90`` frames (one sample each,
42 bytes in API mode 2: the Digi address 0013A2... always holds an escaped
0x13). The libraries are driven exactly as their own reader threads drive them,
with an in-memory object in place of the serial port:

- python-xbee: ``ZigBee.wait_read_frame()`` (``APIFrame.fill`` byte by byte,
  ``parse``, then ``_split_response`` into a dict), and its framing alone
  (``_wait_for_frame``);
- digi-xbee: ``XBeeSerialPort.wait_for_frame()`` then ``factory.build_frame()``,
  as its ``PacketListener.run`` does;
- ours: ``FrameDecoder.feed()`` with 64 KiB chunks (and with each payload
  decoded into a ``SamplesPacket``).

Run: ``.venv/bin/python benchmarks/bench_decoder.py [--frames 200000] [--repeat 3]``.
Each figure is the best of ``--repeat`` runs, in frames per second of wall time and
of process CPU time (what one core delivers when the machine is shared).
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from elltio.capture.protocol import (  # noqa: E402
    FrameDecoder,
    RxFrame,
    decode_samples_payload,
    encode_rx_frame,
    encode_samples_payload,
)

CHUNK = 65536


def make_stream(n: int, api_mode: int) -> bytes:
    """``n`` small 0x90 frames, one sample each."""
    return b"".join(
        encode_rx_frame(
            encode_samples_payload(k & 0xFFFF, (k * 10_000) & 0xFFFFFFFF, 10_000, 0, [(k, -k, 2 * k)]),
            api_mode=api_mode,
        )
        for k in range(n)
    )


class MemorySerial:
    """The few serial-port methods python-xbee's reader calls, over a bytes buffer."""

    def __init__(self, data: bytes) -> None:
        self._buf = io.BytesIO(data)
        self._left = len(data)

    def read(self, size: int = 1) -> bytes:
        out = self._buf.read(size)
        self._left -= len(out)
        return out

    def inWaiting(self) -> int:  # noqa: N802 (python-xbee's name)
        return self._left


def ours(data: bytes, api_mode: int, n: int) -> int:
    dec = FrameDecoder(api_mode=api_mode)
    got = 0
    for k in range(0, len(data), CHUNK):
        got += len(dec.feed(data[k : k + CHUNK]))
    return got


def ours_with_payload(data: bytes, api_mode: int, n: int) -> int:
    dec = FrameDecoder(api_mode=api_mode)
    got = 0
    for k in range(0, len(data), CHUNK):
        for ev in dec.feed(data[k : k + CHUNK]):
            if type(ev) is RxFrame:
                decode_samples_payload(ev.payload)
                got += 1
    return got


def python_xbee(data: bytes, api_mode: int, n: int) -> int:
    from xbee import ZigBee

    xb = ZigBee(MemorySerial(data), escaped=api_mode == 2)
    for _ in range(n):
        xb.wait_read_frame()
    return n


def python_xbee_framing(data: bytes, api_mode: int, n: int) -> int:
    from xbee import ZigBee

    xb = ZigBee(MemorySerial(data), escaped=api_mode == 2)
    for _ in range(n):
        xb._wait_for_frame()
    return n


def digi_xbee(data: bytes, api_mode: int, n: int) -> int:
    from digi.xbee.models.mode import OperatingMode
    from digi.xbee.packets import factory
    from digi.xbee.serial import XBeeSerialPort

    class MemoryPort(XBeeSerialPort):
        def __init__(self, buf: bytes) -> None:  # no real port behind it
            self._mem = io.BytesIO(buf)
            self._is_reading = False

        def read(self, size: int = 1) -> bytes:
            return self._mem.read(size)

    mode = OperatingMode.ESCAPED_API_MODE if api_mode == 2 else OperatingMode.API_MODE
    port = MemoryPort(data)
    got = 0
    for _ in range(n):
        raw = port.wait_for_frame(mode)
        factory.build_frame(raw, mode)
        got += 1
    return got


def timed(
    func: Callable[[bytes, int, int], int], data: bytes, api_mode: int, n: int, repeat: int
) -> tuple[float, float]:
    """Best frames per second of wall time and of process CPU time over ``repeat`` runs.

    CPU time is what one core delivers when the machine is shared; checks every
    frame was read.
    """
    best_wall = best_cpu = 0.0
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        got = func(data, api_mode, n)
        dt, dc = time.perf_counter() - t, time.process_time() - c
        if got != n:
            raise SystemExit(f"{func.__name__}: read {got} frames, expected {n}")
        best_wall, best_cpu = max(best_wall, n / dt), max(best_cpu, n / max(dc, 1e-9))
    return best_wall, best_cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200_000, help="frames for our decoder")
    parser.add_argument("--library-frames", type=int, default=20_000, help="frames for the libraries")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for api_mode in (2, 1):
        big = make_stream(args.frames, api_mode)
        small = make_stream(args.library_frames, api_mode)
        frame_bytes = len(big) / args.frames
        results = [
            ("ours: FrameDecoder.feed", timed(ours, big, api_mode, args.frames, args.repeat)),
            ("ours: feed + payload decode", timed(ours_with_payload, big, api_mode, args.frames, args.repeat)),
            ("python-xbee wait_read_frame", timed(python_xbee, small, api_mode, args.library_frames, args.repeat)),
            ("python-xbee framing only", timed(python_xbee_framing, small, api_mode, args.library_frames, args.repeat)),
            ("digi-xbee wait_for_frame+build", timed(digi_xbee, small, api_mode, args.library_frames, args.repeat)),
        ]
        reference = results[2][1]
        for name, (wall, cpu) in results:
            rows.append((api_mode, frame_bytes, name, wall, cpu, cpu / reference[1]))
    print(f"{'mode':>4} {'bytes/frame':>11}  {'parser':<31} {'frames/s wall':>13} "
          f"{'frames/s CPU':>13} {'vs python-xbee (CPU)':>21}")
    for api_mode, frame_bytes, name, wall, cpu, ratio in rows:
        print(f"{api_mode:>4} {frame_bytes:>11.1f}  {name:<31} {wall:>13,.0f} {cpu:>13,.0f} {ratio:>20.1f}x")
    ours_rows = [r for r in rows if r[2] == "ours: FrameDecoder.feed"]
    cpu_fps, ratio = min(r[4] for r in ours_rows), min(r[5] for r in ours_rows)
    print(f"\ntarget >= 200,000 frames/s and >= 5x python-xbee (per core, worst mode): "
          f"{'met' if cpu_fps >= 200_000 and ratio >= 5 else 'NOT met'} "
          f"({cpu_fps:,.0f} frames/s, {ratio:.1f}x); wall-clock figures depend on the machine's load")

if __name__ == "__main__":
    main()
