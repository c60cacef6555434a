"""What a user waits for before the first simulation of an n-machine system: building,
generating and compiling the RK4 integrator (roll-outs and step, one library) with a cold
code cache, against n.

Run: python benchmarks/bench_integrator_build.py [N ...]   (default 2 10 39 100)
Each n in a fresh cache directory and a fresh process (so CasADi's symbolic model is built
too, as on a first run); the first n is the baseline of the ratio column.
"""

import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from symdfl.symbolic.dfl import derive_law
n, kind = int(sys.argv[1]), sys.argv[2]
derive_law(n)
t1 = time.perf_counter()
from symdfl.sim.integrators import integrator
I = integrator(n, kind)
t2 = time.perf_counter()
print(json.dumps({"model": t1 - t0, "integrator": t2 - t1,
                  "libraries": len({str(l) for l in I.libraries}),
                  "compile": max(r.compile_seconds for r in [I.step, *I.rolls.values()]),
                  "c_bytes": max(r.code_bytes for r in [I.step, *I.rolls.values()])}))
"""


def main():
    ns = [int(a) for a in sys.argv[1:]] or [2, 10, 39, 100]
    print(f"{'n':>4s} {'model (s)':>9s} {'integrator (s)':>14s} {'of it gcc (s)':>13s} "
          f"{'ratio':>6s} {'C bytes':>9s} {'libraries':>9s}")
    base = None
    for n in ns:
        env = dict(os.environ, SYMDFL_CACHE=tempfile.mkdtemp(prefix="symdfl-build-"))
        p = subprocess.run([sys.executable, "-c", CHILD, str(n), "dfl"], capture_output=True,
                           text=True, env=env, check=True)
        r = json.loads(p.stdout.strip().splitlines()[-1])
        base = base or r["integrator"]
        print(f"{n:4d} {r['model']:9.2f} {r['integrator']:14.2f} {r['compile']:13.2f} "
              f"{r['integrator'] / base:6.1f} {r['c_bytes']:9d} {r['libraries']:9d}", flush=True)


if __name__ == "__main__":
    main()
