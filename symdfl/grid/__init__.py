"""The network: admittance matrices, Kron reduction of every fault stage, the power flow and
the machines' operating point."""
