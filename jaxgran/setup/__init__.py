"""Layer 4: what a run is made of: prescribed motions, initial conditions, the Scene and its
factories, and scene files (TOML)."""
