"""The fixed cost numba puts on every process that runs a compiled kernel, whatever the kernel: fresh interpreters
(one child per figure, median of ``--repeats``), each timing from its own start:

- ``python -c pass``: the interpreter;
- ``import numpy``;
- ``import numba``;
- ``import numba`` and then the first call of a trivial ``@njit(cache=True)`` loop (no BLAS, no LAPACK) whose
  compiled code is already in numba's cache: numba's CPU target set-up, which also imports scipy.linalg;
- the same call without the import counted separately, and whether scipy.linalg is loaded after it.

This is the floor under `boomsim run`'s setup that no change to boomsim's kernels can remove (docs/performance.md,
"Where session 10 leaves the speed targets").  The trivial kernel is written to a temporary folder and compiled
once before the timed children.  Prints figures, asserts nothing.

    .venv/bin/python benchmarks/bench_numba_floor.py [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

KERNEL = '''
from numba import njit


@njit(cache=True)
def total(a):
    s = 0.0
    for x in a:
        s += x
    return s
'''

CHILD = r'''
import sys, time, json
t0 = time.perf_counter()
import numpy as np
t1 = time.perf_counter()
import numba
t2 = time.perf_counter()
sys.path.insert(0, sys.argv[1])
import floor_kernel
floor_kernel.total(np.ones(3))
t3 = time.perf_counter()
print(json.dumps({"numpy": t1 - t0, "numba": t2 - t1, "first cached call": t3 - t2,
                  "scipy.linalg loaded": "scipy.linalg" in sys.modules}))
'''


def _wall(cmd):
    t = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "floor_kernel.py").write_text(KERNEL)
        subprocess.run([sys.executable, "-c", CHILD, tmp], check=True, capture_output=True)   # compile once
        interp, parts, whole = [], [], []
        for _ in range(args.repeats):
            interp.append(_wall([sys.executable, "-c", "pass"])[0])
            w, out = _wall([sys.executable, "-c", CHILD, tmp])
            whole.append(w)
            parts.append(json.loads(out))
    med = statistics.median
    print(f"fresh processes, median of {args.repeats} (wall, s); {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"  interpreter (python -c pass)          {med(interp):.3f}")
    for key in ("numpy", "numba", "first cached call"):
        print(f"  {key:<38}{med(p[key] for p in parts):.3f}")
    print(f"  whole child (start to exit)           {med(whole):.3f}")
    print(f"  scipy.linalg loaded after the call:   {all(p['scipy.linalg loaded'] for p in parts)}")


if __name__ == "__main__":
    main()
