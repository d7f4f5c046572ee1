"""The coordinator radio's AT parameters: read and set AP, BD and NP over API frames.

:class:`Radio` talks to the XBee on the PC's serial port (pyserial) through AT
command frames (``0x08``) built with python-xbee's command definitions and
frame codec, and reads the ``0x88`` responses with our :class:`FrameDecoder`
(so brace data arriving meanwhile is skipped, not fatal). :class:`RadioState`
is the other side: the parameters of a simulated coordinator, answering
those frames as a real one would (used by :mod:`elltio.capture.simulator`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from elltio.capture.errors import ConfigError, LinkError
from elltio.capture.frames import FrameDecoder
from elltio.capture.protocol import OtherFrame

#: XBee BD parameter value -> baud rate.
BAUD_CODES = {0: 1200, 1: 2400, 2: 4800, 3: 9600, 4: 19200, 5: 38400, 6: 57600, 7: 115200, 8: 230400}
BAUD_TO_CODE = {baud: code for code, baud in BAUD_CODES.items()}
#: AT response status byte -> meaning.
STATUS = {0: "OK", 1: "ERROR", 2: "invalid command", 3: "invalid parameter", 4: "transmission failure"}
AT_RESPONSE = 0x88


def build_at_frame(command: str, parameter: bytes = b"", frame_id: int = 1, api_mode: int = 2) -> bytes:
    """An AT command API frame (``0x08``), built with python-xbee.

    Parameters
    ----------
    command
        Two-letter AT command, e.g. ``"AP"``.
    parameter
        Value to set (big-endian bytes); empty to read the parameter.
    frame_id
        1..255 (0 would ask the radio not to answer).
    api_mode
        1 or 2 (escaped).
    """
    from xbee.backend.base import XBeeBase
    from xbee.backend.zigbee import ZigBee
    from xbee.frame import APIFrame

    if len(command) != 2 or not command.isascii():
        raise ConfigError(f"AT command: expected two ASCII letters, got {command!r}")
    if not 1 <= frame_id <= 255:
        raise ConfigError(f"frame_id: expected 1..255, got {frame_id!r}")

    class _Spec:  # python-xbee's builder only needs the command definitions
        api_commands = ZigBee.api_commands

    data = XBeeBase._build_command(
        _Spec(), "at", frame_id=bytes((frame_id,)), command=command.upper().encode(),
        parameter=bytes(parameter),
    )
    return APIFrame(data, escaped=api_mode == 2).output()


def _int_bytes(value: int) -> bytes:
    return value.to_bytes(max(1, (value.bit_length() + 7) // 8), "big")


@dataclass
class RadioState:
    """A simulated coordinator's parameters; :meth:`respond` answers AT frames.

    Changes to AP and BD take effect after the response is sent
    (:meth:`apply_pending`), as on a real radio.
    """

    api_mode: int = 2
    baud: int = 115200
    max_payload: int = 84
    saved: bool = False
    _pending: dict[str, int] = field(default_factory=dict)

    def respond(self, data: bytes) -> bytes:
        """The ``0x88`` frame data answering an AT frame's data (after its type byte)."""
        if len(data) < 3:
            return bytes((AT_RESPONSE, data[0] if data else 0)) + b"??" + b"\x02"
        frame_id, cmd, param = data[0], data[1:3].decode("ascii", "replace").upper(), data[3:]
        status, value = self._handle(cmd, param)
        return bytes((AT_RESPONSE, frame_id)) + cmd.encode("ascii", "replace") + bytes((status,)) + value

    def _handle(self, cmd: str, param: bytes) -> tuple[int, bytes]:
        if cmd == "AP":
            if not param:
                return 0, bytes((self.api_mode,))
            if int.from_bytes(param, "big") not in (0, 1, 2):
                return 3, b""
            self._pending["api_mode"] = int.from_bytes(param, "big")
            return 0, b""
        if cmd == "BD":
            if not param:
                return 0, _int_bytes(BAUD_TO_CODE.get(self.baud, 7))
            code = int.from_bytes(param, "big")
            if code not in BAUD_CODES:
                return 3, b""
            self._pending["baud"] = BAUD_CODES[code]
            return 0, b""
        if cmd == "NP":
            return (1, b"") if param else (0, self.max_payload.to_bytes(2, "big"))
        if cmd in ("WR", "AC"):
            self.saved = self.saved or cmd == "WR"
            return 0, b""
        return 2, b""

    def apply_pending(self) -> None:
        """Apply the AP/BD changes once their response has been sent."""
        for key, value in self._pending.items():
            setattr(self, key, value)
        self._pending.clear()


class Radio:
    """The coordinator XBee on a serial port, driven through AT command frames.

    Parameters
    ----------
    port
        Serial port path.
    baud, api_mode
        How the radio is expected to talk now.
    timeout
        Seconds to wait for each answer.
    """

    def __init__(self, port: str, baud: int = 115200, api_mode: int = 2, timeout: float = 1.0) -> None:
        import serial

        if api_mode not in (1, 2):
            raise ConfigError(f"api_mode: expected 1 or 2, got {api_mode!r}")
        self.port, self.baud, self.api_mode, self.timeout = port, baud, api_mode, timeout
        try:
            self._serial = serial.Serial(port, baud, timeout=0.05)
        except (serial.SerialException, ValueError) as exc:
            raise LinkError(f"cannot open serial port {port}: {exc}") from exc
        self._decoder = FrameDecoder(api_mode=api_mode)
        self._frame_id = 0

    def close(self) -> None:
        """Close the serial port."""
        self._serial.close()

    def __enter__(self) -> "Radio":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def command(self, command: str, parameter: bytes = b"") -> bytes:
        """Send one AT command; return the parameter bytes of the OK answer.

        Raises
        ------
        LinkError
            When nothing answers within the timeout, or the radio answers with
            an error status.
        """
        import serial

        self._frame_id = self._frame_id % 255 + 1
        frame = build_at_frame(command, parameter, self._frame_id, self.api_mode)
        deadline = time.monotonic() + self.timeout
        try:
            self._serial.write(frame)
            while time.monotonic() < deadline:
                for ev in self._decoder.feed(self._serial.read(4096)):
                    answer = self._match(ev, command)
                    if answer is not None:
                        return answer
        except serial.SerialException as exc:
            raise LinkError(f"serial port {self.port} failed: {exc}") from exc
        raise LinkError(
            f"no answer from the radio on {self.port} within {self.timeout:g} s; "
            f"is it in API mode {self.api_mode} at {self.baud} baud?"
        )

    def _match(self, ev: Any, command: str) -> bytes | None:
        if not isinstance(ev, OtherFrame) or ev.frame_type != AT_RESPONSE or len(ev.data) < 4:
            return None
        if ev.data[0] != self._frame_id or ev.data[1:3].decode("ascii", "replace") != command.upper():
            return None
        status = ev.data[3]
        if status != 0:
            raise LinkError(
                f"the radio on {self.port} refused AT{command.upper()}: status {status} "
                f"({STATUS.get(status, 'unknown')})"
            )
        return ev.data[4:]

    def info(self) -> dict[str, int]:
        """Read AP, BD and NP: ``{"api_mode", "baud", "max_payload"}``."""
        ap = int.from_bytes(self.command("AP"), "big")
        bd = int.from_bytes(self.command("BD"), "big")
        np_ = int.from_bytes(self.command("NP"), "big")
        return {"api_mode": ap, "baud": BAUD_CODES.get(bd, bd), "max_payload": np_}

    def setup(self, api_mode: int = 2, baud: int = 115200, write: bool = True) -> dict[str, int]:
        """Set AP and BD (then save them with WR); return the parameters read back."""
        if api_mode not in (1, 2):
            raise ConfigError(f"api_mode: expected 1 or 2, got {api_mode!r}")
        if baud not in BAUD_TO_CODE:
            raise ConfigError(f"baud: expected one of {sorted(BAUD_TO_CODE)}, got {baud!r}")
        self.command("AP", bytes((api_mode,)))
        self.api_mode = api_mode  # the radio answers in the new mode from now on
        self._decoder = FrameDecoder(api_mode=api_mode)
        self.command("BD", bytes((BAUD_TO_CODE[baud],)))
        self.baud = baud
        self._serial.baudrate = baud
        if write:
            self.command("WR")
        return self.info()


def radio_info(port: str, baud: int = 115200, api_mode: int = 2, timeout: float = 1.0) -> dict[str, int]:
    """Open the port, read AP/BD/NP, close it."""
    with Radio(port, baud, api_mode, timeout) as radio:
        return radio.info()


def radio_setup(
    port: str,
    api_mode: int = 2,
    baud: int = 115200,
    *,
    current_baud: int = 115200,
    current_api_mode: int = 2,
    timeout: float = 1.0,
) -> dict[str, int]:
    """Open the port at the current settings, set AP and BD, save, and read back."""
    with Radio(port, current_baud, current_api_mode, timeout) as radio:
        return radio.setup(api_mode, baud)
