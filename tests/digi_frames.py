"""Receive frames built by Digi's own library (digi-xbee), independently of our encoder."""

from digi.xbee.models.address import XBee16BitAddress, XBee64BitAddress
from digi.xbee.models.mode import OperatingMode
from digi.xbee.packets.common import ReceivePacket
from digi.xbee.packets.raw import RX16Packet, RX64Packet

from elltio.capture.payload import encode_samples_payload

ADDR64 = 0x0013A20040A1B2C3
ADDR16 = 0x1A2B


def digi_frame(payload, frame_type=0x90, source64=ADDR64, source16=ADDR16, rssi=40, api_mode=2, options=0x01):
    """The API frame a coordinator hands the PC for an RF payload, as digi-xbee builds it."""
    mode = OperatingMode.ESCAPED_API_MODE if api_mode == 2 else OperatingMode.API_MODE
    a64 = XBee64BitAddress(source64.to_bytes(8, "big"))
    a16 = XBee16BitAddress(source16.to_bytes(2, "big"))
    if frame_type == 0x90:
        packet = ReceivePacket(a64, XBee16BitAddress.from_hex_string("FFFE"), options, rf_data=payload, op_mode=mode)
    elif frame_type == 0x80:
        packet = RX64Packet(a64, rssi, options, rf_data=payload, op_mode=mode)
    else:
        packet = RX16Packet(a16, rssi, options, rf_data=payload, op_mode=mode)
    return bytes(packet.output(escaped=api_mode == 2))


def samples_frame(seq, t0_us, counts, period_us=10000, flags=0, **kw):
    """A samples packet (our payload: the spec's layout) inside a digi-xbee receive frame."""
    return digi_frame(encode_samples_payload(seq, t0_us, period_us, flags, counts), **kw)
