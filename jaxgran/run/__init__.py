"""Layer 6: running a scene: the step composed from its effects, and the driver (chunked
``lax.scan``, checks, saving, progress, continuation)."""
