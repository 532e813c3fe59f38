"""Verification of the model: forward simulation in MuJoCo and measured drive-force logs."""
