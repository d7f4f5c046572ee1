"""What a capture did, for a person: the summary printed when it ends."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: A clock drift is stated only when two standard errors are within this (ppm).
DRIFT_MEANINGFUL_PPM = 50.0


@dataclass
class CaptureSummary:
    """What a capture did: where it wrote, how much, what was lost, why it stopped."""

    directory: Path
    samples: int
    brace_seconds: float
    wall_seconds: float
    frames_ok: int
    bad_frames: int
    junk_bytes: int
    samples_lost: int
    packets_lost: int
    duplicates: int
    late: int
    gaps: list[dict[str, Any]]
    outages: list[dict[str, Any]]
    stopped: str
    zero_count: dict[str, float] | None
    drift_ppm: float | None
    recovered: list[Path] = field(default_factory=list)
    error: str | None = None
    time_backwards: int = 0
    drift_ppm_stderr: float | None = None
    brace_address: str | None = None
    restarts: int = 0
    other_sources: dict[str, int] = field(default_factory=dict)

    def text(self) -> str:
        """A few lines for a person."""
        link_gaps = sum(1 for g in self.gaps if g["kind"] not in ("uncalibrated", "brace_restart"))
        lines = [
            f"session: {self.directory}",
            f"  brace {self.brace_address or '(none heard)'}: {self.samples} samples, "
            f"{self.brace_seconds:.2f} s ({self.wall_seconds:.1f} s wall)",
            f"  stopped: {self.stopped}",
            f"  frames ok {self.frames_ok}, bad {self.bad_frames}, junk bytes {self.junk_bytes}, "
            f"duplicates {self.duplicates}, late {self.late}",
            f"  lost: {self.samples_lost} samples in {link_gaps} gap(s) ({self.packets_lost} packets); "
            f"link outages: {len(self.outages)}",
        ]
        if self.zero_count:
            lines.append("  zero counts: " + ", ".join(f"{j} {z:.2f}" for j, z in self.zero_count.items()))
        if self.restarts:
            unwritten = sum(g["samples_missing"] for g in self.gaps if g["kind"] == "uncalibrated")
            lines.append(f"  brace restarted {self.restarts} time(s): {unwritten} sample(s) before a new "
                         "still window not written (gaps 'brace_restart', 'uncalibrated')")
        if self.other_sources:
            heard = ", ".join(f"{a} ({n} packets)" for a, n in self.other_sources.items())
            lines.append(f"  other braces heard and kept out of the session: {heard}")
        if self.time_backwards:
            lines.append(f"  warning: {self.time_backwards} packet(s) refused because brace time went back")
        lines += _drift_lines(self.drift_ppm, self.drift_ppm_stderr)
        for path in self.recovered:
            lines.append(f"  recovered a partial session left by an earlier capture: {path} "
                         "(session.json rewritten from what is on disk)")
        if self.error:
            lines.append(f"  error: {self.error}")
        return "\n".join(lines)


def _drift_lines(ppm: float | None, stderr: float | None) -> list[str]:
    if ppm is None or stderr is None:
        return []
    if 2 * stderr > DRIFT_MEANINGFUL_PPM:
        return [f"  brace clock vs PC: not measurable in a session this short (+-{2 * stderr:.0f} ppm)"]
    return [f"  brace clock vs PC: {ppm:+.1f} +- {2 * stderr:.1f} ppm (2 standard errors)"]


def build_summary(directory: Path, snap: dict[str, Any], final: dict[str, Any], stopped: str,
                  recovered: list[Path], error: BaseException | None, last_t_s: float | None) -> CaptureSummary:
    """The summary of a finished capture from its last snapshot and its final ``session.json``."""
    meta = snap["meta"]
    stats = meta["link_stats"]
    rec, dec = stats["receiver"], stats["decoder"]
    cal = meta.get("calibration")
    simulator = final.get("simulator") or {}
    fast = simulator.get("speed", 1.0) != 1.0  # a simulator faster than real time: no clock to read
    clock = meta.get("clock") or {}
    bound = meta.get("brace_address")
    return CaptureSummary(
        directory=directory,
        samples=int(final["samples_written"]),
        brace_seconds=0.0 if last_t_s is None else last_t_s,
        wall_seconds=snap["elapsed_s"],
        frames_ok=dec["frames_ok"], bad_frames=snap["bad_frames"], junk_bytes=dec["junk_bytes"],
        samples_lost=rec["samples_lost"], packets_lost=rec["packets_lost"],
        duplicates=rec["duplicates"], late=rec["late"],
        gaps=meta["gaps"], outages=meta["link_outages"], stopped=stopped,
        zero_count=None if cal is None else dict(cal["zero_count"]),
        drift_ppm=None if fast else clock.get("drift_ppm"),
        drift_ppm_stderr=None if fast else clock.get("drift_ppm_stderr"),
        recovered=recovered, error=None if error is None else str(error),
        time_backwards=rec["time_backwards"], brace_address=bound, restarts=rec.get("restarts", 0),
        other_sources={a: e["packets"] for a, e in stats.get("sources", {}).items() if a != bound and e["packets"]},
    )
