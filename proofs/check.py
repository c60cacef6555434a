"""Re-verify the certificates in this folder (or those named) in exact rational arithmetic.

Run: python proofs/check.py [CERT.json ...]
Uses the standard library only: it loads ``symdfl/certification/proofcheck.py`` by path (not the symdfl
package, so none of casadi, cvxpy or numpy is imported).
"""

import importlib.util
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("proofcheck", HERE.parent / "symdfl" / "certification" / "proofcheck.py")
proofcheck = importlib.util.module_from_spec(spec)
spec.loader.exec_module(proofcheck)

if __name__ == "__main__":
    files = sys.argv[1:] or sorted(str(p) for p in HERE.glob("*.json"))
    sys.exit(proofcheck.main(files))
