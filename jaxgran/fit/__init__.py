"""Layer 7: fitting params to targets with optax (forward or reverse mode), bounds, fit
histories, and vmap parameter sweeps."""
