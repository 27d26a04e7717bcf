"""FOCOPS (Zhang, Vuong & Ross, NeurIPS 2020) as one compiled JAX program.

    from focops_jax.config import paper_config
    from focops_jax.train import make_train

    cfg = paper_config("hopper-speed", total_samples=100_000)
    trainer = make_train(cfg)
    state, metrics = trainer.train(None, cfg.hparams())   # None: the key comes from hp.seed

Modules, one job each: `config` (static config, traced hyper-parameters), `envs` (env lookup),
`networks` + `distributions` (policy and critics), `normalization` (running obs statistics), `rollout`,
`gae`, `episodes` (episode statistics and J_C estimate), `batch` (advantages/targets -> update batch),
`lagrange` (the nu step), `optim`, `critics`, `epochs` (shuffled minibatch epochs with early stop),
`algos.*` (each algorithm's update rule only), `train` (the program), `theory` (tabular Theorem 1).
"""

__version__ = "0.1.0"
