"""Variation operators of the real-coded baselines (NSGA-II, GDE3), in the bounded forms of Deb's
NSGA-II code (pymoo's): simulated binary crossover, polynomial mutation and bit-flip mutation.

Their rates and distribution indices may be traced (runtime hyperparameters); the bounds are
static (they choose the operators' form).
"""

import math

import jax
import jax.numpy as jnp

SBX_VARIABLE_RATE = 0.5  # Deb's code and pymoo: each variable of a crossing pair crosses w.p. this
SBX_EPS = 1e-14  # a variable in which the two parents are closer than this does not cross


def sbx(
    key: jax.Array,
    x1: jax.Array,
    x2: jax.Array,
    rate: float | jax.Array,
    eta: float | jax.Array,
    lower: float = -math.inf,
    upper: float = math.inf,
) -> tuple[jax.Array, jax.Array]:
    """Simulated binary crossover (Deb & Agrawal 1995) in the bounded form of Deb's NSGA-II code.

    A pair crosses with probability `rate`; then each variable w.p. SBX_VARIABLE_RATE (not where
    the parents are within SBX_EPS), the two children swapped w.p. 0.5; clipped into bounds.

    Args:
      x1, x2: (P, D) the pairs' parents.
    Returns:
      the two children, each (P, D).
    """
    k_pair, k_var, k_u, k_swap = jax.random.split(key, 4)
    pairs, dim = x1.shape
    mate = jax.random.uniform(k_pair, (pairs, 1)) < rate
    cross = mate & (jax.random.uniform(k_var, (pairs, dim)) < SBX_VARIABLE_RATE)
    cross &= jnp.abs(x1 - x2) > SBX_EPS
    y1, y2 = jnp.minimum(x1, x2), jnp.maximum(x1, x2)
    gap = jnp.where(cross, y2 - y1, 1.0)
    u = jax.random.uniform(k_u, (pairs, dim))
    power = 1.0 / (eta + 1.0)

    def spread(alpha):  # beta_q of the bounded SBX; alpha = 2 (no bound): the plain SBX
        near = u <= 1.0 / alpha
        return jnp.where(near, u * alpha, 1.0 / (2.0 - u * alpha)) ** power

    def alpha(distance):  # 2 - beta^-(eta + 1), beta = 1 + 2 distance to the bound / gap
        return 2.0 - (1.0 + 2.0 * distance / gap) ** -(eta + 1.0)

    if math.isinf(lower) and math.isinf(upper):
        low_spread = high_spread = spread(2.0)
    else:
        low_spread, high_spread = spread(alpha(y1 - lower)), spread(alpha(upper - y2))
    c1 = 0.5 * (y1 + y2 - low_spread * gap)
    c2 = 0.5 * (y1 + y2 + high_spread * gap)
    c1, c2 = jnp.clip(c1, lower, upper), jnp.clip(c2, lower, upper)
    swap = jax.random.uniform(k_swap, (pairs, dim)) < 0.5
    child1, child2 = jnp.where(swap, c2, c1), jnp.where(swap, c1, c2)
    return jnp.where(cross, child1, x1), jnp.where(cross, child2, x2)


def polynomial_mutation(
    key: jax.Array,
    x: jax.Array,
    rate: float | jax.Array,
    eta: float | jax.Array,
    lower: float = -math.inf,
    upper: float = math.inf,
    span: float | jax.Array = 1.0,
) -> jax.Array:
    """Polynomial mutation (Deb & Goyal 1996), each variable w.p. `rate`, in the bounded form
    of Deb's NSGA-II code (pymoo's); without bounds, the plain form with x_u - x_l = span.

    Args:
      x: (..., D).
    Returns:
      (..., D), clipped into bounds.
    """
    k_mut, k_u = jax.random.split(key)
    mutate = jax.random.uniform(k_mut, x.shape) < rate
    u = jax.random.uniform(k_u, x.shape)
    power = 1.0 / (eta + 1.0)
    if math.isfinite(lower) and math.isfinite(upper):
        width = upper - lower
        near_low = (1.0 - (x - lower) / width) ** (eta + 1.0)
        near_high = (1.0 - (upper - x) / width) ** (eta + 1.0)
    else:
        width, near_low, near_high = span, 0.0, 0.0
    down = u <= 0.5
    base = jnp.where(
        down,
        2.0 * u + (1.0 - 2.0 * u) * near_low,
        2.0 * (1.0 - u) + 2.0 * (u - 0.5) * near_high,
    )
    step = base**power
    y = jnp.clip(x + jnp.where(down, step - 1.0, 1.0 - step) * width, lower, upper)
    return jnp.where(mutate, y, x)


def bitflip(key: jax.Array, bits: jax.Array, rate: float | jax.Array | None) -> jax.Array:
    """Each bit (0.0 or 1.0) of (N, H) flipped w.p. `rate` (None: 1 / H)."""
    if bits.shape[-1] == 0:
        return bits
    rate = 1.0 / bits.shape[-1] if rate is None else rate
    flip = jax.random.uniform(key, bits.shape) < rate
    return jnp.where(flip, 1.0 - bits, bits)
