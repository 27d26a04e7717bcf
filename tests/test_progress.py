"""`focops train`'s progress display: a live bar only where stdout is a terminal, plain lines anywhere else."""

import io

from focops_jax import progress


class FakeTerminal(io.StringIO):
  """A stream that says it is a TTY, as a terminal's stdout does."""

  def isatty(self) -> bool:
    return True


def test_a_terminal_gets_the_live_bar_and_anything_else_plain_lines(monkeypatch):
  monkeypatch.delenv("TERM", raising=False)
  assert isinstance(progress.open_display(100, stream=io.StringIO()), progress.Lines)   # a log, a pipe
  bar = progress.open_display(100, stream=FakeTerminal())
  try:
    assert isinstance(bar, progress.Bar)
  finally:
    bar.close()
  monkeypatch.setenv("TERM", "dumb")  # a terminal that cannot redraw a line
  assert isinstance(progress.open_display(100, stream=FakeTerminal()), progress.Lines)


def test_the_bar_shows_samples_rate_and_time_left_with_the_lines_above_it(monkeypatch):
  monkeypatch.delenv("TERM", raising=False)
  monkeypatch.setenv("COLUMNS", "160")  # rich sizes the bar to the terminal's width
  terminal = FakeTerminal()
  bar = progress.open_display(102_400, 0, "focops on probe-speed", stream=terminal)
  bar.print("     5     10,240 a progress line")
  bar.update(51_200, rate=2_048.0, left=25.0)
  bar.close()
  shown = terminal.getvalue()
  assert "a progress line" in shown and "focops on probe-speed" in shown
  assert "51,200/102,400 samples" in shown and "2,048 samples/s" in shown and "25 s left" in shown


def test_plain_lines_go_to_their_stream_one_by_one():
  stream = io.StringIO()
  lines = progress.open_display(100, stream=stream)
  lines.print("first")
  lines.update(50, rate=float("nan"), left=None)  # no bar: nothing to draw
  lines.print("second")
  lines.close()
  assert stream.getvalue() == "first\nsecond\n"


def test_the_sweep_bar_counts_the_samples_of_all_its_runs(monkeypatch):
  """focops sweep's display: its total is every run's samples, and each chunk's fraction moves it."""
  from focops_jax import progress, sweep_cli
  from focops_jax.config import TrainConfig

  updates = []

  class Recorder:
    def __init__(self, total, done, description, live):
      self.total, self.description = total, description

    def print(self, line):
      pass

    def update(self, done, rate, left):
      updates.append((done, rate, left))

    def close(self):
      pass

  monkeypatch.setattr(progress, "open_display",
                      lambda total, done=0, description="", stream=None, live=None: Recorder(total, done, description,
                                                                                             live))
  config = TrainConfig(env="probe-speed", num_envs=4, unroll_length=8, minibatch_size=8, total_samples=320)
  display, on_progress = sweep_cli._progress_display(config, {"lam": (0.5, 1.0, 2.0)}, (0, 1))
  assert display.total == 6 * 10 * 32 and display.description == "sweep focops on probe-speed"
  on_progress(0.25, None)
  on_progress(0.5, 12.0)
  assert [u[0] for u in updates] == [480.0, 960.0] and updates[1][2] == 12.0
  assert updates[0][1] != updates[0][1] and updates[1][1] > 0  # no rate before two chunks, then samples/s
