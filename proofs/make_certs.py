"""Issue the certificates of the built-in case that the test suite re-checks.

Run: python proofs/make_certs.py
Writes proofs/wang1997_designed.json (the designed gains, at the stated bounds) and
proofs/wang1997_paper.json (the printed gains: not certified at the stated bounds, so the
certificate is for the largest alpha found, 0.389 of every bound).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # this checkout's symdfl

from symdfl.data.load import load_case  # noqa: E402
from symdfl.certification.certify import certify  # noqa: E402

HERE = Path(__file__).resolve().parent
CASE_FILE = HERE.parent / "symdfl" / "data" / "cases" / "wang1997.toml"

if __name__ == "__main__":
    case = load_case(CASE_FILE)
    for gains in ("designed", "paper"):
        r = certify(case, gains, out=HERE / f"wang1997_{gains}.json",
                    case_file=CASE_FILE)
        print(gains, "certified at alpha = 1" if r.feasible else "not certified at alpha = 1",
              f"alpha* = {r.alpha_star:.4g}", "->", r.certificate)
