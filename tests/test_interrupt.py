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


def test_a_deadline_stops_a_job_before_the_chunk_that_would_end_past_it(monkeypatch, capsys):
  import time

  from focops_jax import runner

  def step(state):
    time.sleep(0.1)
    return state + 1, {"x": [state]}

  with interrupt.graceful():
    limit = interrupt.process_seconds() + 0.55  # the deadline counts from the process's start
    run = runner.Run(None, {"kind": "test"}, 0, deadline_s=limit)
    segment = run.drive(step, 0, total=20, chunk=1, on_chunk=lambda c: None, snapshot=lambda d, h: (d, h, {}))
    # 0.1 s a chunk: the 6th would end past 0.55 s (fewer where a loaded machine makes the chunks slower)
    assert segment.end == "stopped" and 1 <= segment.done <= 5
    assert interrupt.process_seconds() < limit + 0.05  # stopped before the limit, not one chunk after it
  assert interrupt.reason() == "at the FOCOPS_STOP_AFTER time limit"
  assert "would end past it: stopping here with a checkpoint" in capsys.readouterr().err
  # no deadline, or a job that ends in time: every chunk runs
  with interrupt.graceful():
    for deadline in (None, interrupt.process_seconds() + 60.0):
      monkeypatch.delenv("FOCOPS_STOP_AFTER", raising=False)
      run = runner.Run(None, {"kind": "test"}, 0, deadline_s=deadline)
      assert run.drive(step, 0, total=4, chunk=1, on_chunk=lambda c: None,
                       snapshot=lambda d, h: (d, h, {})).end == "finished"
  interrupt.request()
  assert interrupt.reason() == "on a signal"  # a signal's stop is worded as before
  interrupt.clear()


@pytest.mark.parametrize("value, message", [("ten", "not a number"), ("-5", "positive"), ("inf", "positive")])
def test_a_bad_deadline_is_named(monkeypatch, value, message):
  monkeypatch.setenv("FOCOPS_STOP_AFTER", value)
  with pytest.raises(ValueError, match=f"FOCOPS_STOP_AFTER='{value}': .*{message}"):
    interrupt.deadline_s()
  monkeypatch.setenv("FOCOPS_STOP_AFTER", "530")
  assert interrupt.deadline_s() == 530.0
