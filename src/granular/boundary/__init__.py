"""Boundary control shared by every solver: wall stresses, stiffness and the mode update."""
