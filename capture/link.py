"""The serial link: a reader thread that only reads the port, in the style of pyserial's ``serial.threaded``.

:class:`PortReader` opens the port with pyserial, reads with a timeout (never
a busy loop: ``read`` blocks in ``select`` up to ``read_timeout_s``) and hands
each chunk, with its PC arrival time, to a callback (which feeds the decoder
and queues the bytes for the writer; it must not block).

The port vanishing (cable pulled) is detected within a second: pyserial raises
``SerialException``/``OSError`` on a dead device, and a port whose reads keep
returning nothing is checked with ``os.path.exists`` every ``check_s``. Without
``reconnect`` the reader stops and reports a :class:`~elltio.capture.errors.LinkError`;
with it, it polls for the port every ``poll_s`` (0.3 s), reopens it and goes
on, each outage recorded in :attr:`PortReader.outages`.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any, Callable

import serial

from elltio.capture.errors import ConfigError, LinkError
from elltio.capture.radio import BAUD_CODES

OnData = Callable[[bytes, float], None]


def check_baud(baud: int) -> int:
    """A baud rate the coordinator XBee can be set to (its BD register's list).

    Raises
    ------
    ConfigError
        Any other number.
    """
    if isinstance(baud, bool) or baud not in BAUD_CODES.values():
        rates = ", ".join(str(b) for b in BAUD_CODES.values())
        raise ConfigError(f"--baud {baud!r}: expected one of the XBee's rates (BD register): {rates}")
    return int(baud)


def open_port(port: str, baud: int = 115200, timeout: float = 0.1, **kwargs: Any) -> serial.Serial:
    """Open a serial port with pyserial (8N1, no flow control unless told).

    Raises
    ------
    LinkError
        When the port does not exist or cannot be opened.
    """
    try:
        return serial.Serial(port, baudrate=baud, timeout=timeout, **kwargs)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise LinkError(f"serial port {port}: cannot open it ({exc})") from exc


class PortReader(threading.Thread):
    """Read a serial port in a thread and hand the bytes to ``on_data`` (see the module doc).

    Parameters
    ----------
    port
        Device path (``/dev/ttyUSB0``; a pty path in tests).
    on_data
        Called in the reader thread with ``(bytes, pc_monotonic_time)``.
    baud, serial_kwargs
        pyserial settings.
    reconnect
        Wait for a vanished port to come back instead of stopping.
    read_timeout_s, check_s, poll_s
        Read timeout, interval of the existence check when reads stay empty,
        and polling interval while waiting for the port.
    """

    def __init__(
        self,
        port: str,
        on_data: OnData,
        *,
        baud: int = 115200,
        reconnect: bool = False,
        read_timeout_s: float = 0.1,
        check_s: float = 0.5,
        poll_s: float = 0.3,
        serial_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(name="elltio-reader", daemon=True)
        self.port, self.on_data, self.baud = port, on_data, baud
        self.reconnect = reconnect
        self.read_timeout_s, self.check_s, self.poll_s = read_timeout_s, check_s, poll_s
        self.serial_kwargs = dict(serial_kwargs or {})
        self.serial: serial.Serial | None = None
        self.alive = threading.Event()
        self.alive.set()
        self.connected = threading.Event()
        self.stopped = threading.Event()
        self.error: BaseException | None = None
        self.vanished: str | None = None
        self.outages: list[dict[str, Any]] = []
        self.bytes_read = 0
        self.reads = 0

    def start_open(self) -> "PortReader":
        """Open the port now (so that a missing port fails here, in the caller), then start."""
        self.serial = open_port(self.port, self.baud, self.read_timeout_s, **self.serial_kwargs)
        self.connected.set()
        self.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the thread to end and wait for it (the port is closed by the thread)."""
        self.alive.clear()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout)

    def run(self) -> None:
        try:
            while self.alive.is_set():
                reason = self._read_until_vanished()
                if reason is None:
                    break
                self._close()
                self.vanished = reason
                if not self.reconnect:
                    self.error = LinkError(f"serial port {self.port} vanished ({reason})")
                    break
                if not self._wait_for_port(reason):
                    break
        except BaseException as exc:  # noqa: BLE001 - the callback failed: report, stop
            self.error = exc
        finally:
            self._close()
            self.connected.clear()
            self.stopped.set()

    def _read_until_vanished(self) -> str | None:
        """Read until stopped (None) or the port vanishes (the reason)."""
        ser = self.serial
        assert ser is not None
        empty_since = time.monotonic()
        while self.alive.is_set():
            try:
                data = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError/AttributeError: pyserial closed under us
                return f"read failed: {exc}"
            now = time.monotonic()
            if data:
                self.reads += 1
                self.bytes_read += len(data)
                empty_since = now
                self.on_data(data, now)
            elif now - empty_since >= self.check_s:
                if not os.path.exists(self.port):
                    return "the device is gone"
                empty_since = now
        return None

    def _wait_for_port(self, reason: str) -> bool:
        """Poll for the port; True when reopened, False when stopped meanwhile."""
        self.connected.clear()
        outage = {"start_pc": time.monotonic(), "reason": reason, "end_pc": None, "duration_s": None}
        self.outages.append(outage)
        while self.alive.is_set():
            time.sleep(self.poll_s)
            if not os.path.exists(self.port):
                continue
            try:
                self.serial = serial.Serial(self.port, baudrate=self.baud, timeout=self.read_timeout_s, **self.serial_kwargs)
            except (serial.SerialException, OSError):
                continue
            outage["end_pc"] = time.monotonic()
            outage["duration_s"] = outage["end_pc"] - outage["start_pc"]
            self.vanished = None
            self.connected.set()
            return True
        return False

    def _close(self) -> None:
        if self.serial is not None:
            try:
                self.serial.close()
            except (serial.SerialException, OSError):
                pass
            self.serial = None

    def stats(self) -> dict[str, Any]:
        """Bytes and reads so far, and the outages (PC monotonic seconds)."""
        return {"bytes_read": self.bytes_read, "reads": self.reads, "outages": [dict(o) for o in self.outages]}
