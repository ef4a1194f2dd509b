"""A soak: consecutive short runs through the CLI with randomised valid options.

Every run must end with exit code 0 and no traceback on stderr; the script prints each
command's outcome and a count. Run as ``python benchmarks/soak.py [--runs 50] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from qpbench.solvers import available

NATIVE = ["osqp", "piqp", "clarabel"]  # proxsuite: minutes per LMPC lap in cold mode
GENERIC = ["qpsolvers:osqp", "qpsolvers:piqp", "qpsolvers:clarabel", "scs", "qpalm"]


def options(rng: random.Random, out: Path) -> list[str]:
    installed = set(available())
    solvers = rng.sample([s for s in NATIVE + GENERIC if s in installed], k=rng.randint(1, 2))
    controllers = rng.sample(["lqr", "mpc", "lmpc"], k=rng.randint(1, 3))
    args = ["--solvers", ",".join(solvers), "--controllers", ",".join(controllers),
            "--track", "loop", "--laps", str(rng.randint(1, 2)),
            "--modes", ",".join(rng.sample(["cold", "warm", "hot"], k=rng.randint(1, 2))),
            "--profiles", rng.choice(["default", "low", "mid", "default,high"]),
            "--constraints", rng.choice(["safe", "paper", "paper,safe"]),
            "--horizon", str(rng.choice([10, 20, 30])),
            "--safe-set-points", str(rng.choice([40, 60])),
            "--case-timeout", "600", "--out", str(out), "-q"]
    if rng.random() < 0.5:
        args.append("--no-replay")
    if rng.random() < 0.3:
        args += ["--budget-ms", str(rng.choice([1, 5, 50]))]
    if rng.random() < 0.3:
        args.append("--in-process")
    return args


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    failures, started = 0, time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            argv = options(rng, Path(tmp) / f"run{i}")
            proc = subprocess.run([sys.executable, "-m", "qpbench.cli.main", *argv],
                                  capture_output=True, text=True)
            bad = proc.returncode != 0 or "Traceback" in proc.stderr
            failures += bad
            print(f"{i + 1:3d} exit {proc.returncode} {'FAIL' if bad else 'ok'}: "
                  f"{' '.join(a for a in argv if not a.startswith(tmp))}")
            if bad:
                print(proc.stderr[-2000:])
    print(f"{args.runs - failures} of {args.runs} runs ended cleanly in "
          f"{time.perf_counter() - started:.0f} s")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
