"""The reader thread over a real pseudo-terminal and pyserial: no loss, vanish within 1 s, reconnect, no busy loop."""

import os
import threading
import time
import tty

import pytest

from elltio.capture.errors import LinkError
from elltio.capture.link import PortReader, open_port


class Pty:
    """A pty whose master side we write; ``link`` is a symlink to the slave (like /dev/serial/by-id)."""

    def __init__(self, link=None):
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.slave_path = os.ttyname(slave)
        os.close(slave)
        self.path = self.slave_path
        if link is not None:
            if os.path.lexists(link):
                os.unlink(link)
            os.symlink(self.slave_path, link)
            self.path = str(link)

    def write(self, data):
        view = memoryview(data)
        while view:
            n = os.write(self.master, view[:1024])
            view = view[n:]

    def close(self):
        os.close(self.master)


class Sink:
    def __init__(self):
        self.chunks, self.times = [], []
        self.lock = threading.Lock()

    def __call__(self, data, t):
        with self.lock:
            self.chunks.append(data)
            self.times.append(t)

    @property
    def data(self):
        with self.lock:
            return b"".join(self.chunks)


def thread_cpu(thread):
    """CPU seconds (user + system) used so far by one thread, from /proc (Linux)."""
    with open(f"/proc/self/task/{thread.native_id}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_every_byte_arrives_in_order():
    pty, sink = Pty(), Sink()
    reader = PortReader(pty.path, sink).start_open()
    payload = bytes(range(256)) * 200
    pty.write(payload)
    assert wait_for(lambda: len(sink.data) == len(payload))
    assert sink.data == payload
    reader.stop()
    assert reader.error is None and reader.stopped.is_set()
    pty.close()


def test_missing_port_is_a_link_error(tmp_path):
    with pytest.raises(LinkError, match="no-such-tty: cannot open"):
        open_port(str(tmp_path / "no-such-tty"))


def test_vanished_port_is_detected_within_a_second():
    pty, sink = Pty(), Sink()
    reader = PortReader(pty.path, sink).start_open()
    pty.write(b"abc")
    assert wait_for(lambda: sink.data == b"abc")
    t = time.monotonic()
    pty.close()
    assert reader.stopped.wait(1.0)
    assert time.monotonic() - t < 1.0
    assert isinstance(reader.error, LinkError) and "vanished" in str(reader.error)


def test_idle_port_is_not_a_busy_loop():
    pty, sink = Pty(), Sink()
    reader = PortReader(pty.path, sink).start_open()
    before = thread_cpu(reader)
    time.sleep(1.0)
    assert thread_cpu(reader) - before < 0.05  # a spinning reader would use the whole second
    reader.stop()
    pty.close()


def test_waiting_for_a_vanished_port_is_not_a_busy_loop(tmp_path):
    pty, sink = Pty(tmp_path / "brace"), Sink()
    reader = PortReader(pty.path, sink, reconnect=True).start_open()
    os.unlink(tmp_path / "brace")
    pty.close()
    assert wait_for(lambda: reader.outages, 1.0)
    before = thread_cpu(reader)
    time.sleep(1.0)
    assert thread_cpu(reader) - before < 0.05
    reader.stop()
    assert reader.error is None


def test_reconnect_continues_when_the_port_comes_back(tmp_path):
    link = tmp_path / "brace"
    pty, sink = Pty(link), Sink()
    reader = PortReader(str(link), sink, reconnect=True, poll_s=0.2).start_open()
    pty.write(b"before-")
    assert wait_for(lambda: sink.data == b"before-")
    os.unlink(link)  # the cable is pulled: the device node goes away (the name first: a freed
    pty.close()      # pty number soon serves another program, which the name would lead to)
    assert wait_for(lambda: reader.outages and not reader.connected.is_set(), 1.0)
    time.sleep(0.5)
    pty2 = Pty(link)  # plugged in again (a new pty behind the same name)
    assert wait_for(reader.connected.is_set, 2.0)
    pty2.write(b"after")
    assert wait_for(lambda: sink.data == b"before-after")
    (outage,) = reader.outages
    assert outage["duration_s"] >= 0.5 and "read failed" in outage["reason"]
    reader.stop()
    assert reader.error is None
    pty2.close()
