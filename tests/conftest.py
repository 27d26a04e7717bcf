"""Test-wide setup: the command lines called in-process leave no persistent XLA cache behind (hermetic runs;
tests/test_compile_cache.py switches it on in a subprocess on purpose)."""

import os

os.environ["FOCOPS_COMPILE_CACHE"] = "off"
