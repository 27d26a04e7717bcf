"""Checkpoints of a real MJX task: its TrainState holds MJX Data (with zero-size leaves, which orbax refuses
and the checkpointer rebuilds from the layout) and must still restore bit for bit and train on identically.

The end-to-end hopper-speed run (~1.5 min of CPU, most of it compiling) runs under -m slow; the default suite
checks the zero-size leaves on a small pytree of the same kinds of leaves."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import checkpoint
from focops_jax.config import TrainConfig
from focops_jax.train import make_train
from test_reliability import assert_trees_identical


def test_zero_size_leaves_of_every_kind_round_trip_beside_the_others(tmp_path):
  state = {"act": jnp.zeros((2, 0), jnp.float32), "efc": jnp.zeros((0,), jnp.int32),
           "keys": jax.random.split(jax.random.key(3), 0), "key": jax.random.key(4),
           "qpos": jnp.arange(6, dtype=jnp.float32).reshape(2, 3), "contact": {"dist": jnp.zeros((2, 0, 4))}}
  checkpoints = checkpoint.Checkpointer(str(tmp_path / "checkpoints"))
  identity = {"kind": "train", "config": {"env": "none"}}
  checkpoints.save(1, state, {}, {"kind": "train", "identity": identity, "iteration": 1})
  restored = checkpoints.restore(jax.eval_shape(lambda: state), identity)
  checkpoints.close()
  assert_trees_identical(restored.state, state)
  assert restored.state["keys"].shape == (0,) and jax.dtypes.issubdtype(restored.state["keys"].dtype,
                                                                         jax.dtypes.prng_key)


@pytest.mark.slow
def test_an_mjx_task_checkpoint_restores_bit_exact_and_training_continues_identically(tmp_path):
  trainer = make_train(TrainConfig(env="hopper-speed", total_samples=2 * 8 * 4, num_envs=2, unroll_length=8,
                                   minibatch_size=8, num_epochs=1))
  hp = trainer.hparams()
  state, _ = trainer.run(trainer.init(None, hp), hp, num_iterations=1)
  zero_size = [leaf for leaf in jax.tree.leaves(state) if np.size(leaf) == 0]
  assert zero_size, "hopper's MJX state no longer has zero-size leaves: this test lost its point"
  checkpoints = checkpoint.Checkpointer(str(tmp_path / "checkpoints"))
  identity = {"kind": "train", "config": trainer.config}
  checkpoints.save(1, state, {"samples": np.array([16], np.int32)}, {"kind": "train", "identity": identity,
                                                                     "iteration": 1})
  restored = checkpoints.restore(jax.eval_shape(trainer.init, None, hp), identity)
  checkpoints.close()
  assert_trees_identical(restored.state, state)
  continued, metrics = trainer.run(state, hp, num_iterations=1)
  resumed, resumed_metrics = trainer.run(restored.state, hp, num_iterations=1)
  assert_trees_identical(resumed, continued)
  assert_trees_identical(resumed_metrics, metrics)
  assert int(resumed.iteration) == 2
