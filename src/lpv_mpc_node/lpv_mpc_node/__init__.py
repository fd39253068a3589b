"""LPV-MPC: the paper's linear-parameter-varying baseline (docs/lpv_mpc.md)."""
