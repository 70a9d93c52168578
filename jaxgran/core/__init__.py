"""Layer 0, the foundation: grid, state and trajectory pytrees, params, scheme choices, the
Motion interface, stencils, sub-stepping, time plans and errors. Imports nothing above it."""
