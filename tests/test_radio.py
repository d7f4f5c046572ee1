"""The radio helper: AT command frames over a real pty, answered by the simulated coordinator."""

import os
import time
import tty

import pytest
from typer.testing import CliRunner
from xbee.frame import APIFrame

from elltio.capture.errors import LinkError
from elltio.capture.protocol import FrameDecoder, OtherFrame, RxFrame
from elltio.capture.radio import Radio, RadioState, build_at_frame, radio_info, radio_setup
from elltio.capture.simulator import BraceSimulator


@pytest.fixture
def streaming():
    """A coordinator receiving a brace stream while it answers AT commands."""
    sim = BraceSimulator.from_exercise("exercise2", 60.0, speed=20, baud=115200, preroll_s=0.0)
    sim.start()
    yield sim
    sim.stop()


def test_at_frame_bytes():
    # the XBee manual's "ATAP" read: 7E 00 04 08 01 41 50 65
    assert build_at_frame("AP") == bytes.fromhex("7e 00 04 08 01 41 50 65")
    raw = build_at_frame("BD", b"\x07", frame_id=0x11, api_mode=2)
    assert raw == APIFrame(b"\x08\x11BD\x07", escaped=True).output() and b"\x7d\x31" in raw
    assert FrameDecoder(api_mode=2).feed(raw) == [OtherFrame(0x08, b"\x11BD\x07")]


def test_radio_state_answers_like_a_coordinator():
    state = RadioState(api_mode=2, baud=115200)
    assert state.respond(b"\x05AP") == b"\x88\x05AP\x00\x02"
    assert state.respond(b"\x06BD") == b"\x88\x06BD\x00\x07"
    assert state.respond(b"\x07NP") == b"\x88\x07NP\x00\x00\x54"
    assert state.respond(b"\x08AP\x01") == b"\x88\x08AP\x00"
    assert state.api_mode == 2  # applied only after the answer went out
    state.apply_pending()
    assert state.api_mode == 1
    assert state.respond(b"\x09ZZ")[4] == 2 and state.respond(b"\x0aNP\x00\x10")[4] == 1
    assert state.respond(b"\x0bBD\x0f")[4] == 3


def test_info_while_the_brace_streams(streaming):
    assert radio_info(streaming.port) == {"api_mode": 2, "baud": 115200, "max_payload": 84}
    assert streaming.sent["at_commands"] == 3 and streaming.sent["packets"] > 0


def test_setup_switches_the_coordinator_and_its_stream(streaming):
    info = radio_setup(streaming.port, api_mode=1, baud=57600)
    assert info == {"api_mode": 1, "baud": 57600, "max_payload": 84}
    assert streaming.radio.api_mode == 1 and streaming.radio.baud == 57600 and streaming.radio.saved
    import serial

    with serial.Serial(streaming.port, 57600, timeout=0.1) as ser:
        ser.reset_input_buffer()
        time.sleep(0.3)
        events = FrameDecoder(api_mode=1).feed(ser.read(4096))
    assert any(isinstance(e, RxFrame) for e in events)  # the brace data now comes in mode 1


def test_refused_command_says_why(streaming):
    with Radio(streaming.port) as radio:
        with pytest.raises(LinkError, match="refused ATZZ: status 2 .invalid command"):
            radio.command("ZZ")
        assert radio.command("NP") == b"\x00\x54"


def test_silent_port_gives_a_clear_error_within_the_timeout():
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    try:
        t = time.monotonic()
        with pytest.raises(LinkError) as err:
            radio_info(port, timeout=1.0)
        assert time.monotonic() - t >= 0.9  # it waited for the timeout, not less
        assert str(err.value) == (
            f"no answer from the radio on {port} within 1 s; is it in API mode 2 at 115200 baud?"
        )
    finally:
        os.close(master)
        os.close(slave)


def test_api_mode_1_radio():
    sim = BraceSimulator.idle(api_mode=1, baud=9600).start()
    try:
        assert radio_info(sim.port, baud=9600, api_mode=1) == {
            "api_mode": 1, "baud": 9600, "max_payload": 84,
        }
    finally:
        sim.stop()


def test_cli_radio_info_and_setup():
    from elltio.pipeline import cmd_simulate
    from elltio.pipeline.cli import app

    if not any(g.name == "radio" for g in app.registered_groups):
        cmd_simulate.register(app)
    sim = BraceSimulator.idle().start()
    try:
        res = CliRunner().invoke(app, ["radio", "info", "--port", sim.port])
        assert res.exit_code == 0 and "api_mode 2" in res.stdout and "baud 115200" in res.stdout
        res = CliRunner().invoke(app, ["radio", "setup", "--port", sim.port, "--baud", "230400"])
        assert res.exit_code == 0 and "baud 230400" in res.stdout
        assert sim.radio.baud == 230400
    finally:
        sim.stop()
    res = CliRunner().invoke(app, ["radio", "info", "--port", sim.port])  # the port is gone
    assert res.exit_code == 3 and "cannot open serial port" in res.output
