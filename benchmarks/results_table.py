"""Host time of a sweep's results table (`results.csv.gz`) over a paper-scale grid: the table rewritten whole
after every chunk (what sweeps did before `sweep_files.ResultsTable` appended) against appended chunk by chunk.

The sweep's host waits on this after each chunk while the device idles, so it adds to the wall time of every
grid. Shape: 100 runs x 488 iterations (Table 5's grid per task: 10 lambda x 10 seeds x 1e6 samples at 2048
per iteration), 8-iteration chunks (the progress interval a 488-iteration study sweep gets), the metric
columns of a FOCOPS sweep, random values. Writes one JSON file naming the device (the host CPU).

    .venv/bin/python -m benchmarks.results_table --out benchmarks/results/results-table-cpu-2core.json
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from focops_jax import metadata, outputs, sweep_files
from focops_jax.config import paper_config
from focops_jax.sweep_files import hparam_rows

METRICS = ("samples", "cost_value_loss", "episode_cost", "episode_discounted_cost", "episode_length",
           "episode_return", "episodes_finished", "epochs", "gate_fraction", "jc_hat", "kl", "nonfinite", "nu",
           "policy_grad_norm", "policy_loss", "policy_lr", "step_cost", "step_reward", "value_loss", "value_lr")


def measure(num_runs: int, num_iterations: int, chunk: int, folder: str) -> dict:
  config = paper_config("hopper-speed", algo="focops")
  points = [{"lam": 1.5, "seed": seed} for seed in range(num_runs)]
  hparams = hparam_rows(config.hparams(), points)
  rng = np.random.default_rng(0)
  metrics = {name: rng.random((num_runs, num_iterations)).astype(np.float32) for name in METRICS}
  ends = list(range(chunk, num_iterations, chunk)) + [num_iterations]

  def so_far(done: int) -> dict:
    return {name: values[:, :done] for name, values in metrics.items()}

  rewrite = []
  for done in ends:  # the whole table formatted, compressed and written again after each chunk
    start = time.perf_counter()
    sweep_files.write_tidy_csv(os.path.join(folder, "rewrite.csv.gz"), config, points, hparams, so_far(done))
    rewrite.append(time.perf_counter() - start)
  table = sweep_files.ResultsTable(os.path.join(folder, "append.csv.gz"), config, points, hparams)
  append = []
  for done in ends:
    start = time.perf_counter()
    table.extend([so_far(done)])
    append.append(time.perf_counter() - start)
  return {"num_runs": num_runs, "num_iterations": num_iterations, "chunk": chunk, "chunks": len(ends),
          "rewrite_total_s": sum(rewrite), "rewrite_last_chunk_s": rewrite[-1],
          "append_total_s": sum(append), "append_worst_chunk_s": max(append),
          "file_bytes": os.path.getsize(os.path.join(folder, "append.csv.gz"))}


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--runs", type=int, default=100)
  parser.add_argument("--iterations", type=int, default=488)
  parser.add_argument("--chunk", type=int, default=8)
  parser.add_argument("--out", required=True, help="results JSON")
  args = parser.parse_args(argv)
  with tempfile.TemporaryDirectory() as folder:
    row = measure(args.runs, args.iterations, args.chunk, folder)
  doc = {"device": metadata.device_name(), "cpu_count": os.cpu_count(), "commit": metadata.git_commit(),
         "rows": [row]}
  outputs.write_json(args.out, doc)
  print(f"{doc['device']}: rewrite {row['rewrite_total_s']:.1f} s over {row['chunks']} chunks "
        f"(last {row['rewrite_last_chunk_s']:.2f} s), append {row['append_total_s']:.1f} s "
        f"(worst chunk {row['append_worst_chunk_s']:.2f} s) -> {args.out}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
