"""Analysis on top of simulation: the derivation audit, critical clearing times, the controller
comparison, the robustness study, small-signal modes and the audit of a certificate's hypotheses."""
