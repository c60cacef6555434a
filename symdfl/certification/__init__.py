"""Certification: the S-procedure LMI of Theorem 3.1 (cvxpy + Clarabel), alpha*, the synthesis
LMI, exact certificates and their stand-alone checker."""
