"""The main job (``elltio demo``): the simulated brace streams the paper's exercises through a
real pseudo-terminal, the capture stage records them, then each goes through the one flow
every entry point shares (:func:`elltio.pipeline.run.process_session`).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from elltio.pipeline.errors import PipelineError
from elltio.pipeline.report import write_index
from elltio.pipeline.run import SessionResult, process_session

#: (exercise, speed factor, motion seconds or None for the paper's length) of the demo.
#: Exercise 1 is 500 s of motion: at 50x it streams in 10 s; exercise 2 (100 s) at 10x.
DEMO_PLAN = (("exercise1", 50.0, None), ("exercise2", 10.0, None))
#: The test suite's fast mode: exercise 1 shortened to 150 s (three cycles), exercise 2 whole at 50x.
FAST_PLAN = (("exercise1", 50.0, 150.0), ("exercise2", 50.0, None))
#: The fast mode's routine: 2 sets of 2 repetitions, 10 s rest (the demo: the paper's prescriptions).
FAST_PRESCRIPTION = (2, 2, 10.0)
#: A radio link as it is in a clinic: a few packets lost, corrupted or preceded by noise
#: (per-packet probabilities), so that the report's link section has something to show.
DEMO_FAULTS = {"drop": 0.002, "corrupt": 0.002, "garbage": 0.002}


@dataclass
class DemoResult:
    """Result of :func:`run_demo`: the index report and each session's result."""

    report: Path
    sessions: list[SessionResult]
    wall_s: float
    capture_s: float

    @property
    def passed(self) -> bool:
        """True when every session passed."""
        return all(s.passed for s in self.sessions)


def _capture_one(out: Path, exercise: str, speed: float, duration: float | None, seed: int,
                 config: dict[str, Any]) -> tuple[Path, str]:
    """Stream one simulated exercise through a pty and record it: (session dir, summary)."""
    import io

    from elltio.capture.capture import capture_simulated
    from elltio.capture.live import LiveView

    session_dir = out / exercise / "session"
    summary = capture_simulated(session_dir, exercise=exercise, speed=speed, duration_s=duration, seed=seed,
                                faults=dict(DEMO_FAULTS),
                                patient_id="DEMO-01", config=config,
                                live=LiveView(out=io.StringIO(), interactive=False))
    return Path(summary.directory), summary.text()


def warm_up() -> None:
    """Import the stages and load the closed-loop kernels (numba's cache) in a worker."""
    from elltio.export.control.verify import verify_reference

    t = np.arange(2000) * 1e-3
    still = np.zeros((t.size, 2))
    verify_reference(t, still, still, still, scenarios=("nominal",))


def _process_all(sessions: list[Path], config_file: str | Path | None, pool: Any,
                 prescription: tuple[int, int, float] | None) -> list[SessionResult]:
    """Process sessions, in the worker pool when there is one."""
    kwargs = {"config_file": config_file, "prescription": prescription}
    if pool is None:
        return [process_session(d, d.parent, **kwargs) for d in sessions]
    futures = [pool.submit(process_session, d, d.parent, **kwargs) for d in sessions]
    return [f.result() for f in futures]


def worker_pool(workers: int) -> Any:
    """A process pool for the stages' work (a ``concurrent.futures`` executor).

    Not a plain fork: this process may already run numba's OpenMP threads, and forking
    those is unsafe. A fork server imports the stages once, then forks the workers.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["elltio.fitting.session_fit", "elltio.export.control.verify", "elltio.export.exporter", "elltio.pipeline.report"])
    else:
        ctx = mp.get_context("spawn")
    return ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx)


def run_demo(out_dir: str | Path, *, fast: bool = False, config_file: str | Path | None = None,
             plan: tuple[tuple[str, float, float | None], ...] | None = None, seed: int = 0,
             workers: int | None = None, progress: Callable[[str], None] | None = None) -> DemoResult:
    """The main job: the simulated brace streams the paper's exercises 1 and 2 through a real
    pseudo-terminal, the capture stage records them (concurrently), then each is fitted,
    exported, verified and reported.

    Parameters
    ----------
    out_dir
        Output folder; refused when it already holds a demo (recorded data is never overwritten).
    fast
        Shorter sessions and routines for the test suite (:data:`FAST_PLAN`,
        :data:`FAST_PRESCRIPTION`); otherwise the paper's prescriptions are exported.
    plan
        ``(exercise, speed factor, motion seconds or None)`` per session, overriding the default.
    workers
        Processes for fitting, exporting, verifying and reporting the sessions
        (default: one per session, at most the CPU count).
    progress
        Called with a line of text after each step (the command line prints it on a terminal).

    Returns
    -------
    DemoResult
        ``.report`` is the index page linking each session's report.
    """
    out = Path(out_dir)
    if (out / "report.html").exists():
        raise PipelineError(f"{out}: already holds a demo report; choose another --out (nothing is overwritten)")
    steps = plan or (FAST_PLAN if fast else DEMO_PLAN)
    workers = workers if workers is not None else min(len(steps), os.cpu_count() or 1)
    from elltio.export.envelope import load_checked_config

    say = progress or (lambda _msg: None)
    cfg = load_checked_config(config_file)
    start = time.perf_counter()
    # The workers start (imports, kernels) while the captures stream: those wait on the pty.
    workers = min(workers, len(steps))
    procs = worker_pool(workers) if workers > 1 else None
    try:
        for _ in range(workers if procs else 0):
            procs.submit(warm_up)
        with ThreadPoolExecutor(max_workers=len(steps)) as threads:
            futures = [threads.submit(_capture_one, out, ex, speed, dur, seed + i, cfg)
                       for i, (ex, speed, dur) in enumerate(steps)]
            captured = [f.result() for f in futures]
        capture_s = time.perf_counter() - start
        say(f"captured {len(captured)} sessions through a pseudo-terminal in {capture_s:.1f} s")
        for _session_dir, text in captured:
            say(text)
        results = _process_all([d for d, _text in captured], config_file, procs, FAST_PRESCRIPTION if fast else None)
    finally:
        if procs is not None:
            procs.shutdown()
    for res in results:
        say(f"{res.out_dir.name}: {'PASS' if res.passed else 'FAIL'} "
            + " ".join(f"{k} {v:.1f}s" for k, v in res.timings_s.items()))
    wall = time.perf_counter() - start
    notes = [f"Simulated brace over a real pseudo-terminal; wall time {wall:.1f} s "
             f"(capture {capture_s:.1f} s).", "Every session is synthetic (the built-in simulated therapist)."]
    index = write_index(out / "report.html", "elltio demo", [r.summary() for r in results], notes)
    return DemoResult(index, results, wall, capture_s)
