"""Generate the example sessions in ``data/examples/`` (synthetic, seeded, reproducible).

Each session is the paper's exercise as the brace would record it: 100 Hz,
encoder quantisation 2 pi / 512 rad, white noise 0.01 rad, a human therapist's
drift (frequency +-5 %, amplitude +-10 % over the session), the joints held at
their comfort limits, and a 2 s still pre-roll at the reference pose (the
capture stage calibrates from it; ``session.json`` records the window). The
motion itself lasts the paper's 500 s (exercise 1) and 100 s (exercise 2).

Usage::

    python data/generate_examples.py [--out DIR] [--force]

The same seeds give the same files, byte for byte. Existing sessions are
never overwritten without ``--force`` (then each is rebuilt in a temporary
folder beside it and swapped in).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from elltio.capture.demonstration import LSB_RAD, generate  # noqa: E402
from elltio.capture.session import TABLE1_BODY, Recording, write_session  # noqa: E402

GENERATOR_VERSION = 1
RATE_HZ = 100.0
NOISE_RAD = 0.01
FREQ_DRIFT = 0.05
AMP_DRIFT = 0.10
PREROLL_S = 2.0
#: exercise -> (seed, motion length in seconds)
EXAMPLES = {"exercise1": (2017, 500.0), "exercise2": (2018, 100.0)}
PATIENT_ID = "P0001"


def session_meta(exercise: str, seed: int, duration_s: float) -> dict:
    """The ``session.json`` of one example session."""
    return {
        "session_id": f"example-{exercise}",
        "patient_id": PATIENT_ID,
        "exercise": exercise,
        "synthetic": True,
        "description": (
            f"Synthetic demonstration of the paper's {exercise} by a simulated human therapist "
            "(elltio.capture.demonstration.generate); not a recording of a person."
        ),
        "body": dict(TABLE1_BODY),
        "brace": {"rate_hz": RATE_HZ, "lsb_rad": LSB_RAD, "counts_per_rev": 512, "gear_ratio": 1.0},
        "calibration": {
            "start_s": 0.0,
            "end_s": PREROLL_S,
            "reference_pose_deg": {"hip": 0.0, "knee": 0.0, "ankle": 0.0},
            "method": "still pre-roll held at the reference pose",
        },
        "gaps": [],
        "generator": {
            "script": "data/generate_examples.py",
            "function": "elltio.capture.demonstration.generate",
            "version": GENERATOR_VERSION,
            "seed": seed,
            "duration_s": duration_s,
            "preroll_s": PREROLL_S,
            "noise_rad": NOISE_RAD,
            "lsb_rad": LSB_RAD,
            "freq_drift": FREQ_DRIFT,
            "amp_drift": AMP_DRIFT,
            "clip": True,
        },
    }


def build(exercise: str, directory: Path) -> Path:
    """Generate one example session into ``directory`` (which must not hold one)."""
    seed, duration = EXAMPLES[exercise]
    t, angles = generate(
        exercise, duration_s=duration, rate_hz=RATE_HZ, seed=seed, preroll_s=PREROLL_S,
        freq_drift=FREQ_DRIFT, amp_drift=AMP_DRIFT, noise_rad=NOISE_RAD, lsb_rad=LSB_RAD,
    )
    angles = {joint: q + 0.0 for joint, q in angles.items()}  # no "-0" in the files
    rec = Recording(str(directory / "samples.csv"), t, angles)
    return write_session(directory, rec, session_meta(exercise, seed, duration), float_format="%.6g")


def main(argv: list[str] | None = None) -> int:
    """Write every example session; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "data" / "examples")
    parser.add_argument("--force", action="store_true", help="rebuild sessions that exist")
    args = parser.parse_args(argv)
    for exercise in EXAMPLES:
        target = args.out / exercise
        if (target / "samples.csv").exists() and not args.force:
            print(f"{target}: exists, left as is (use --force to rebuild)")
            continue
        args.out.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{exercise}.", dir=args.out))
        try:
            build(exercise, tmp)
            if target.exists():
                shutil.rmtree(target)
            tmp.rename(target)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        print(f"{target}: written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
