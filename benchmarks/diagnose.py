"""Wall time of ``playmap diagnose`` on a 48-run session (issue: under 10 minutes on 2 cores).

Writes a session of 48 runs (6 forces x 8 accelerations, cello D, beta 0.0899, 0.1 m/s,
0.6 s recorded at 44.1 kHz, the physics simulated at 176.4 kHz) made with the project's
simulator and sensor model (friction unlike the defaults, a hidden effect, noise, low-pass,
hum, DC; nothing in the folder names the effect),
then times the whole ``playmap diagnose SESSION --report ... --workers 2`` command (start-up,
cluster, every stage, report and figures). Prints one JSON line: wall time, the report's own
stage timings, the verdict, and the run simulations it took.

    .venv/bin/python benchmarks/diagnose.py [--effect torsion] [--workers 2] [--runs 48]
        [--model-rate-hz HZ] [--rigid-ends] [--keep DIR]

``--rigid-ends`` declares ``rigid_at_dc = true`` in the session's ``instrument.toml``, so the
calibration fits the ends' yield and loss split too (two more parameters).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FORCES_N = (0.3, 0.4, 0.55, 0.7, 0.9, 1.1)
ACCELS_M_S2 = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6)


def write_session(root: Path, effect: str, runs: int, duration_s: float, seed: int) -> Path:
    """The benchmark's session folder (the first ``runs`` of the force x acceleration grid),
    from the test bowing machine of ``playmap.testing`` (its friction, effects and sensor)."""
    from playmap.testing import write_machine_session

    gestures = [(f, a) for f in FORCES_N for a in ACCELS_M_S2][:runs]
    return write_machine_session(root, effect, gestures, seed=seed, duration_s=duration_s)


def main() -> None:
    from playmap.testing import MACHINE_EFFECTS

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--effect", default="torsion", choices=sorted(MACHINE_EFFECTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=int, default=48)
    parser.add_argument("--duration-s", type=float, default=0.6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model-rate-hz", type=float, help="the model's rate (--model-rate-hz)")
    parser.add_argument(
        "--rigid-ends", action="store_true", help="declare rigid_at_dc = true in instrument.toml"
    )
    parser.add_argument("--keep", type=Path, help="copy the session and report to this folder")
    args = parser.parse_args()
    if not 1 <= args.runs <= len(FORCES_N) * len(ACCELS_M_S2):
        parser.error(f"--runs: must be 1 to {len(FORCES_N) * len(ACCELS_M_S2)}")
    with tempfile.TemporaryDirectory(prefix="bench-diagnose-") as tmp:
        root = Path(tmp)
        folder = write_session(root, args.effect, args.runs, args.duration_s, args.seed)
        if args.rigid_ends:
            toml = folder / "instrument.toml"
            toml.write_text(toml.read_text().replace("[string]", "[string]\nrigid_at_dc = true"))
        report = root / "out" / "report.json"
        cmd = [
            sys.executable,
            "-m",
            "playmap",
            "diagnose",
            str(folder),
            "--report",
            str(report),
            "--workers",
            str(args.workers),
            "--quiet",
        ]
        if args.model_rate_hz is not None:
            cmd += ["--model-rate-hz", str(args.model_rate_hz)]
        load = os.getloadavg()[0]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(f"playmap diagnose failed ({proc.returncode}): {proc.stderr}")
        data = json.loads(report.read_text())
        if args.keep is not None:
            shutil.copytree(root, args.keep, dirs_exist_ok=True)
    print(
        json.dumps(
            {
                "benchmark": "diagnose",
                "runs": args.runs,
                "duration_s": args.duration_s,
                "sample_rate_hz": 44100.0,
                "model_sample_rate_hz": data["settings"]["model_sample_rate_hz"],
                "workers": args.workers,
                "hidden_effect": args.effect,
                "rigid_ends_declared": args.rigid_ends,
                "best_effect": data["best_effect"],
                "error_before": round(data["error_before"], 4),
                "error_after": round(data["error_after"], 4),
                "wall_s": round(wall, 1),
                "stage_s": data.get("timings_s"),
                "target_s": 600.0,
                "target_met": wall < 600.0,
                "load_before": round(load, 2),
                "machine": platform.processor() or platform.machine(),
                "cpus": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()
