"""batching.env_vmap: the same numbers as nested vmaps, with the outer axes merged into one env axis."""

import jax
import jax.numpy as jnp
import numpy as np

from focops_jax.batching import env_vmap


def per_env(state, action):  # depends on the env's own row only, like an env step
  return {"x": jnp.tanh(state["x"] * action[0] + action[1]), "t": state["t"] + 1}


def test_under_vmap_it_equals_nested_vmaps_with_unbatched_arguments_broadcast():
  runs, envs = 3, 4
  state = {"x": jax.random.normal(jax.random.key(0), (runs, envs, 5)), "t": jnp.zeros((envs,), jnp.int32)}
  actions = jax.random.normal(jax.random.key(1), (runs, envs, 2))
  in_axes = ({"x": 0, "t": None}, 0)  # the step counter is shared by the runs: not batched by the outer vmap
  expected = jax.vmap(jax.vmap(per_env), in_axes=in_axes)(state, actions)
  got = jax.jit(jax.vmap(env_vmap(per_env), in_axes=in_axes))(state, actions)
  np.testing.assert_allclose(got["x"], expected["x"], rtol=1e-6)  # jit vs eager tanh: last-bit differences
  np.testing.assert_array_equal(got["t"], np.ones((runs, envs)))
  # Without an outer vmap it is jax.vmap(fn).
  np.testing.assert_allclose(env_vmap(per_env)(jax.tree.map(lambda v: v[0] if v.ndim == 3 else v, state),
                                               actions[0])["x"], expected["x"][0], rtol=1e-6)


def test_an_outer_batch_axis_that_is_not_the_leading_one():
  state = jax.random.normal(jax.random.key(0), (4, 3, 5))  # envs, runs, features: the runs' vmap takes axis 1
  actions = jax.random.normal(jax.random.key(1), (3, 4, 2))
  f = lambda s, a: jnp.sin(s * a[0]) + a[1]
  expected = jax.vmap(jax.vmap(f), in_axes=(1, 0))(state, actions)
  np.testing.assert_allclose(jax.vmap(env_vmap(f), in_axes=(1, 0))(state, actions), expected, rtol=1e-6)


def test_the_env_function_is_traced_once_on_the_merged_batch():
  shapes = []

  def recording(x):
    shapes.append(x.shape)  # at trace time, under jax.vmap(fn): the per-env shape
    return 2.0 * x

  x = jnp.ones((2, 3, 4, 5))  # sweep axis, runs, envs, features
  out = jax.vmap(jax.vmap(env_vmap(recording)))(x)
  np.testing.assert_array_equal(out, 2.0 * x)
  jaxpr = str(jax.make_jaxpr(jax.vmap(jax.vmap(env_vmap(recording))))(x))
  assert "f32[24,5]" in jaxpr  # 2 x 3 x 4 envs in one batch of the per-env function
  assert "f32[2,3,4,5]" in jaxpr and "f32[3,4,5]" not in jaxpr.split("custom_vmap")[-1]
  assert set(shapes) == {(5,)}


def test_key_arrays_and_a_real_env_step_merge():
  from focops_jax import envs

  env = envs.make_env("probe-speed")
  runs, num = 2, 3
  keys = jax.random.split(jax.random.key(0), runs * num).reshape(runs, num)
  state = jax.vmap(env_vmap(env.reset))(keys)
  actions = jnp.full((runs, num, env.action_size), 0.3)
  expected = jax.vmap(jax.vmap(env.step))(jax.vmap(jax.vmap(env.reset))(keys), actions)
  got = jax.jit(jax.vmap(env_vmap(env.step)))(state, actions)
  jax.tree.map(np.testing.assert_allclose, got.obs, expected.obs)
  np.testing.assert_allclose(got.reward, expected.reward)
