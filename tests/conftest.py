"""Test-wide setup.

- The command lines called in-process leave no persistent XLA cache behind (hermetic runs;
  tests/test_compile_cache.py switches it on in a subprocess on purpose).
- Under `pytest -n N --dist loadfile` (`make test`), each file runs on one worker so that its module
  fixtures compile once; the parity files also step the compiled tasks of the env files (a module-level
  cache: `env_testing.compiled`, `test_envs_3d.compiled`), so each pair runs as one unit on one worker.
  Split over two workers, each of the pair compiled every task itself: ~4 min of the suite's CPU time.
"""

import os

os.environ["FOCOPS_COMPILE_CACHE"] = "off"

# file -> the file whose compiled programs it reuses (both then form one xdist work unit)
SHARES_COMPILES_WITH = {"tests/test_parity_planar.py": "tests/test_envs_planar.py",
                        "tests/test_parity_3d.py": "tests/test_envs_3d.py"}


def pytest_xdist_make_scheduler(config, log):
  if config.getvalue("dist") != "loadfile":
    return None  # xdist's own scheduler for the other modes
  from xdist.scheduler import LoadFileScheduling

  class SharedCompileScheduling(LoadFileScheduling):
    def _split_scope(self, nodeid: str) -> str:
      path = super()._split_scope(nodeid)
      return SHARES_COMPILES_WITH.get(path, path)

  return SharedCompileScheduling(config, log)
