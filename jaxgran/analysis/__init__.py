"""Layer 1: what a run is measured by: mixing and segregation indices, bed profiles and angles.
Reads saved arrays; computes nothing of the time step."""
