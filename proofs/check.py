"""Re-verify the certificates in this folder (or those named) in exact rational arithmetic.

Run: python proofs/check.py [CERT.json ...]
Uses the standard library only: it loads ``symdfl/certification/proofcheck.py`` (per-channel
certificates), ``lumpedcheck.py`` (lumped ones, from the compositional certification) and the
reading they share, ``certparse.py``, by path (not the symdfl package, so none of casadi,
cvxpy or numpy is imported).
"""

import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "symdfl" / "certification"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SRC / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod               # the checkers import certparse by this name
    spec.loader.exec_module(mod)
    return mod


certparse = _load("certparse")
proofcheck = _load("proofcheck")
lumpedcheck = _load("lumpedcheck")


def main(files) -> int:
    """One verdict line per certificate; 0 when all are valid."""
    lumped = []
    for f in files:
        try:
            lumped.append(json.loads(Path(f).read_text()).get("lmi_version") == lumpedcheck.VERSION)
        except (OSError, ValueError, AttributeError, RecursionError):
            lumped.append(False)          # the per-channel checker names the problem
    bad = 0
    for f, is_lumped in zip(files, lumped):
        try:
            print((lumpedcheck if is_lumped else proofcheck).check(f))
        except certparse.Rejected as exc:
            print(f"REJECTED: {exc}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    args = sys.argv[1:] or sorted(str(p) for p in HERE.glob("*.json"))
    if not args:
        print("usage: check.py CERT.json [CERT.json ...]", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(args))
