"""Controller design: bounds, Riccati equations, the robust DFL gains, the LQR and exciter
baselines, and the controller registry."""
