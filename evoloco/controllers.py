"""The four controller architectures of thesis section 3.3.3 as masks over one omega (SPEC 2).

One control step, inputs x (I,), context c (H,) (hidden outputs of the previous step):
    a_h = omega[0, h] + sum_i omega[1+i, h] x_i + R sum_k omega[1+I+k, h] c_k
    h   = sigma(a_h) * rho
    a_o = omega[0, H+o] + S sum_i omega[1+i, H+o] x_i + sum_k omega[1+I+k, H+o] h_k
    y   = sigma(a_o)
with (S, R) = (0, 0), (1, 0), (0, 1), (1, 1) for NNType0..3. Masked weights are replaced by zero
(not multiplied), so not even an inf or NaN outside a type's mask changes its behaviour.
"""

import enum

import jax
import jax.numpy as jnp

from evoloco.genome import Genome, sizes

SHARPNESS = 1.0  # D in sigma(z) = 1 / (1 + exp(-D z))


class NNType(enum.IntEnum):
    """The four architectures by code; str() and f-strings give the names configs use
    ("NNType3"), int() the code."""

    TYPE0 = 0  # feed-forward
    TYPE1 = 1  # feed-forward + direct input-output links
    TYPE2 = 2  # Elman recurrence on the hidden units
    TYPE3 = 3  # both

    def __str__(self) -> str:
        return f"NNType{self.value}"


ARCHITECTURES = tuple(f"NNType{t.value}" for t in NNType)  # the names configs use


def links(arch: jax.Array | int) -> tuple[jax.Array, jax.Array]:
    """(S, R) as booleans for an architecture code, traced or not."""
    arch = jnp.asarray(arch, jnp.int32)
    return (arch & 1) == 1, (arch & 2) == 2


def sigma(z: jax.Array) -> jax.Array:
    """Logistic function with sharpness D."""
    return jax.nn.sigmoid(SHARPNESS * z)


def forward(g: Genome, arch: jax.Array | int, x: jax.Array, context: jax.Array):
    """One control step of one controller.

    Args:
      g: one Genome (omega (1+I+H, H+O), rho (H,)).
      arch: NNType code, may be traced.
      x: (I,) inputs. context: (H,) previous hidden outputs.
    Returns:
      y (O,) in (0, 1), next context (H,).
    """
    num_inputs, num_hidden, _ = sizes(g)
    direct, recurrent = links(arch)
    omega = g.omega
    bias = omega[0]
    w_in = omega[1 : 1 + num_inputs]
    w_rec = omega[1 + num_inputs :]
    hp = jax.lax.Precision.HIGHEST
    a_h = (
        bias[:num_hidden]
        + jnp.dot(x, w_in[:, :num_hidden], precision=hp)
        + jnp.dot(context, jnp.where(recurrent, w_rec[:, :num_hidden], 0.0), precision=hp)
    )
    h = jnp.where(g.rho > 0.5, sigma(a_h), 0.0)
    a_o = (
        bias[num_hidden:]
        + jnp.dot(x, jnp.where(direct, w_in[:, num_hidden:], 0.0), precision=hp)
        + jnp.dot(h, w_rec[:, num_hidden:], precision=hp)
    )
    return sigma(a_o), h


def motor_targets(y: jax.Array, max_speed: float = 5.0) -> jax.Array:
    """Controller output in (0, 1) -> target joint velocity 2 max_speed y - max_speed (rad/s)."""
    return 2.0 * max_speed * y - max_speed
