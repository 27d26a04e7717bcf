"""focops_jax.interrupt: the first SIGTERM / SIGINT under `graceful()` only requests a stop; the signal's
default action comes back for a second one; everything is restored after the block; threads are left alone."""

import os
import signal
import threading

import pytest

from focops_jax import interrupt


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_first_signal_requests_a_stop_and_rearms_the_default_action(signum, capsys):
  before = signal.getsignal(signum)
  with interrupt.graceful():
    assert not interrupt.requested()
    os.kill(os.getpid(), signum)  # handled in the main thread at the next bytecode
    assert interrupt.requested()
    assert signal.getsignal(signum) is signal.SIG_DFL  # a second one would end the process
  assert signal.getsignal(signum) is before and not interrupt.requested()
  assert "stopping after the compiled chunk in flight" in capsys.readouterr().err


def test_graceful_clears_a_stale_request_and_installs_nothing_off_the_main_thread():
  interrupt.request()
  with interrupt.graceful():
    assert not interrupt.requested()  # a stop asked for before the command does not stop it
  seen = {}

  def worker():
    with interrupt.graceful():
      seen["handler"] = signal.getsignal(signal.SIGTERM)
  before = signal.getsignal(signal.SIGTERM)
  thread = threading.Thread(target=worker)
  thread.start()
  thread.join()
  assert seen["handler"] is before
