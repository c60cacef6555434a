"""symdfl: the robust decentralized DFL excitation controller of Wang, Guo & Hill (1997).

Pipeline: case data -> network & operating point -> symbolic model -> DFL
derivation -> robust design -> certification -> simulation -> reports.
Nothing is computed at import.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
