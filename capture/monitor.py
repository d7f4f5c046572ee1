"""What the live view shows, measured on the PC while the capture runs.

:class:`LinkMonitor` is fed by the reader thread after each chunk (under the
capture's lock) and turns the stream's counters into the live snapshot's link
keys (see :mod:`elltio.capture.live` for the snapshot):

- ``last_packet_s``: ``time.monotonic()`` of the last samples packet from the
  bound brace; ``state`` is ``"no_data"`` once it is older than :data:`NO_DATA_S`;
- ``lost_samples``: the receiver's count (from the seq) plus, during an outage,
  the samples the brace has sent since its last packet (its sample rate on the
  PC clock), so the count grows while the link is out instead of jumping when
  it returns;
- ``loss_pct_10s``, ``loss_pct_session``: lost over lost plus received;
- ``samples_per_s``: samples received over the brace time they span, in the
  last :data:`RATE_WINDOW_S` of PC time (since the link came back, after an
  outage): steady at 100.0 for a steady 100 Hz, lower by the share lost.
"""

from __future__ import annotations

from collections import deque
from typing import Any

#: No packet from the bound brace for this long (PC seconds): the view says NO DATA.
NO_DATA_S = 0.3
#: PC seconds over which samples/s is measured (on the brace clock).
RATE_WINDOW_S = 2.0
#: PC seconds of the short loss percentage.
LOSS_WINDOW_S = 10.0


def _pct(lost: float, received: float) -> float | None:
    total = lost + received
    return None if total <= 0 else 100.0 * lost / total


class LinkMonitor:
    """Link figures for the live view (see the module doc); ``t_start`` is the capture's start."""

    def __init__(self, t_start: float) -> None:
        self.t_start = t_start
        self.last_packet_s: float | None = None
        self._packets = 0
        # (pc monotonic, samples received, samples lost, session us of the last sample, epoch)
        self._hist: deque[tuple[float, int, int, int, int]] = deque()
        self._per_packet = 1
        self._resumed = t_start

    def update(self, now: float, stream: Any) -> None:
        """After a chunk: note the bound brace's new packets (reader thread)."""
        if stream.packets == self._packets:
            return
        rs = stream.receiver.stats
        if self._hist:
            self._per_packet = max(1, (rs.samples - self._hist[-1][1]) // (stream.packets - self._packets))
        self._packets = stream.packets
        if self.last_packet_s is not None and now - self.last_packet_s > NO_DATA_S:
            self._resumed = now  # after an outage: the rate is measured on the data since
        self.last_packet_s = now
        self._hist.append((now, rs.samples, rs.samples_lost, stream.last_t_us or 0, stream.epoch.index))
        keep = now - max(LOSS_WINDOW_S, RATE_WINDOW_S)
        while len(self._hist) > 2 and self._hist[1][0] <= keep:
            self._hist.popleft()

    def _outage_estimate(self, now: float, stream: Any) -> int:
        """Samples the brace sent since its last packet arrived, once NO DATA shows."""
        ep = stream.epoch
        if self.last_packet_s is None or ep is None or not ep.period_us or now - self.last_packet_s <= NO_DATA_S:
            return 0
        per_pc_s = stream.pc_scale * 1e6 / ep.period_us
        return max(0, int((now - self.last_packet_s) * per_pc_s) - self._per_packet)

    def _rate(self, now: float) -> float | None:
        since = max(now - RATE_WINDOW_S, self._resumed)
        recent = [h for h in self._hist if h[0] >= since and h[4] == self._hist[-1][4]]
        if len(recent) < 2 or recent[-1][3] <= recent[0][3]:
            return None
        return (recent[-1][1] - recent[0][1]) / ((recent[-1][3] - recent[0][3]) / 1e6)

    def snapshot(self, now: float, stream: Any) -> dict[str, Any]:
        """The live snapshot's link keys (capture thread, under the capture's lock)."""
        rs = stream.receiver.stats
        est = self._outage_estimate(now, stream)
        no_data = self.last_packet_s is None or now - self.last_packet_s > NO_DATA_S
        base = (self.t_start, 0, 0)
        for h in self._hist:
            if h[0] > now - LOSS_WINDOW_S:
                break
            base = h[:3]
        received, lost = rs.samples, rs.samples_lost + est
        rate = self._rate(now)
        ep = stream.epoch
        held = 0.0
        if ep is not None and ep.pending:
            held = (ep.last_us - ep.pending[0][0]) / 1e6
        return {
            "last_packet_s": self.last_packet_s,
            "source": stream.sources.bound,
            "rssi_dbm": None if stream.last_rssi is None else -abs(stream.last_rssi),
            "lost_samples": lost,
            "loss_pct_10s": None if self.last_packet_s is None else _pct(lost - base[2], received - base[1]),
            "loss_pct_session": None if self.last_packet_s is None else _pct(lost, received),
            "samples_per_s": 0.0 if no_data and self.last_packet_s is not None else rate,
            "state": "no_data" if no_data else stream.state,
            "epoch": 0 if ep is None else ep.index,
            "still_held_s": held,
            "still_needed_s": stream.settings.still_s,
            "other_sources": sum(1 for a, e in stream.sources.sources.items()
                                 if e["packets"] and a != stream.sources.bound),
        }
