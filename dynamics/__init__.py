"""The mechanism model: geometry, kinematics, friction and Newton–Euler inverse dynamics."""
