"""Sub-stepping of an operator from its own stability limit.

The number of sub-steps is traced (it follows chi, gamma_dot, the velocity, ...), so a new
parameter value never recompiles; a static cap bounds the loop so that the scan has a fixed
length and reverse-mode AD works. Steps past the needed number are skipped with ``lax.cond``
(under ``vmap`` they become selects and cost the full cap).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax


def n_substeps(dt, dt_stable, cap: int):
    """Sub-steps needed for a step ``dt`` [s] when one sub-step may be at most ``dt_stable`` [s].

    Returns (n, ratio): ``n`` in 1..cap (int32) and ``ratio = needed / cap`` (``> 1`` means the
    cap is too small and the operator would be unstable; the driver stops on it).
    """
    dt_stable = lax.stop_gradient(dt_stable)  # an integer count: no gradient, and none of inf
    needed = jnp.ceil(dt / jnp.maximum(dt_stable, jnp.finfo(jnp.result_type(dt_stable)).tiny))
    needed = jnp.maximum(needed, 1.0)
    n = jnp.minimum(needed, cap).astype(jnp.int32)
    return n, needed / cap


def substep(update, carry, dt, n, cap: int):
    """Apply ``carry = update(carry, k, dt / n)`` for ``k = 0 .. n-1`` (``n`` traced, <= cap)."""
    dtype = jax.tree_util.tree_leaves(carry)[0].dtype  # keep float32 runs float32 under x64
    dt_sub = (dt / n).astype(dtype)

    def body(c, k):
        c = lax.cond(k < n, lambda c: update(c, k, dt_sub), lambda c: c, c)
        return c, None

    carry, _ = lax.scan(body, carry, jnp.arange(cap, dtype=jnp.int32))
    return carry
