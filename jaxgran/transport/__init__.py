"""Layer 2: concentration transport on a given flow: advection (flux-limited remap), shear-rate
diffusion and percolation, Cahn-Hilliard."""
