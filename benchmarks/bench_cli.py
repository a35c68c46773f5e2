"""CLI start-up: wall time of ``geovla --help``, ``geovla plugins`` and ``geovla map info`` on a small bundled
map, and whether each imported torch (``python benchmarks/bench_cli.py [--repeat 5]``).

Each command runs in a fresh interpreter (best of ``--repeat``), beside two baselines measured in the same
run: a bare interpreter start and ``import numpy``, so the ratios stay meaningful on a loaded machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

MAP = Path(__file__).resolve().parent.parent / "geovla_core" / "data" / "maps" / "opendrive" / "curve_road_mixed.xodr"

# runs the CLI in-process, then reports whether torch got imported (on stderr, after the command's output)
RUN = ("import sys; from geovla_core.cli.main import main; sys.argv = ['geovla'] + sys.argv[1:]\n"
       "try:\n    main()\nexcept SystemExit:\n    pass\n"
       "print('TORCH', 'torch' in sys.modules, file=sys.stderr)")


def best(cmd: list[str], repeat: int) -> tuple[float, str]:
    times, err = [], ""
    for _ in range(repeat):
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        times.append(time.perf_counter() - t)
        err = p.stderr
    return min(times), err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    bare, _ = best([sys.executable, "-c", "pass"], args.repeat)
    numpy, _ = best([sys.executable, "-c", "import numpy"], args.repeat)
    print(f"{'command':<44}{'best s':>8}{'x bare python':>15}{'x import numpy':>16}  torch imported")
    print(f"{'python -c pass':<44}{bare:8.2f}{1.0:15.1f}{bare / numpy:16.2f}")
    label = 'python -c "import numpy"'
    print(f"{label:<44}{numpy:8.2f}{numpy / bare:15.1f}{1.0:16.2f}")
    for name, argv in (("geovla --help", ["--help"]), ("geovla plugins", ["plugins"]),
                       (f"geovla map info {MAP.name}", ["map", "info", str(MAP)])):
        t, err = best([sys.executable, "-c", RUN, *argv], args.repeat)
        torch = "yes" if "TORCH True" in err else ("no" if "TORCH False" in err else "?")
        print(f"{name:<44}{t:8.2f}{t / bare:15.1f}{t / numpy:16.2f}  {torch}")


if __name__ == "__main__":
    main()
