"""The pseudo-terminal a simulator speaks through, read with pyserial."""

import os
import time

import serial

from elltio.capture.ptyport import PtyPort


def test_a_reader_opening_the_port_is_seen_and_unread_bytes_counted():
    pty = PtyPort()
    try:
        assert pty.wait_for_reader(timeout=0.1) is False
        with serial.Serial(pty.port, 115200, timeout=0.5) as ser:
            assert pty.wait_for_reader(timeout=2.0) is True
            os.write(pty._master, b"\x7e\x00\x01")
            deadline = 50
            while pty.unread_bytes() < 3 and deadline:
                deadline -= 1
                time.sleep(0.01)
            assert pty.unread_bytes() == 3
            assert ser.read(3) == b"\x7e\x00\x01"
            assert pty.unread_bytes() == 0
    finally:
        pty._close()
    assert pty.unread_bytes() == 0 and not os.path.exists(pty.port)
