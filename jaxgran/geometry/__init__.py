"""Layer 1: signed distance functions of bodies and regions, and the rigid motion that carries
a body (drum walls, shafts, blades)."""
