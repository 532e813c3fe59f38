"""Trajectory planning (TOPPRA, CasADi/IPOPT): not yet implemented."""
