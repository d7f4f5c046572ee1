"""A pseudo-terminal that plays a serial device: the port a simulator speaks through.

The simulator writes on the master side; a reader opens the slave path with
pyserial as it would a USB serial port. Kept apart from the brace's behaviour
(:mod:`elltio.capture.simulator`): this module knows terminals, not packets.
"""

from __future__ import annotations

import fcntl
import os
import sys
import termios
import threading
import time
import tty


class PtyPort:
    """The master side of a raw pseudo-terminal, with its slave path as ``port``.

    Attributes
    ----------
    port : str
        The slave path, to open with pyserial.
    """

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._attrs0 = termios.tcgetattr(self._slave)
        self._closed = False
        self._stop = threading.Event()

    def unread_bytes(self) -> int:
        """Bytes written to the pty that the port's reader has not read yet (0 once closed)."""
        if self._closed:
            return 0
        try:
            raw = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int.from_bytes(raw, sys.byteorder, signed=True)

    def wait_for_reader(self, timeout: float | None = None, poll_s: float = 0.05) -> bool:
        """Wait until a program opens the port (True), or ``timeout`` s pass (False).

        pyserial configures the terminal when it opens a port (and discards what was
        waiting), which changes the pty's attributes: that change is the sign. A
        standalone simulator waits for it, so the reader gets the still pre-roll its
        calibration needs, as a therapist holds the leg still until recording starts.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._stop.is_set() and not self._closed:
            if termios.tcgetattr(self._slave) != self._attrs0:
                time.sleep(poll_s)  # let the reader finish opening (and flushing)
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(poll_s)
        return False

    def _close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
