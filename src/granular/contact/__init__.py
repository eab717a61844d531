"""Contact detection, geometry, parameters and the force law, shared by every solver."""
