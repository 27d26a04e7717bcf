"""Figure 1/3's colours: one per algorithm (or threshold fraction) in every panel."""

from experiments.figures import series_colors


def test_an_algorithm_keeps_its_colour_in_a_panel_that_lacks_another():
  series = {("hopper-speed", "PPO-L"): 0, ("hopper-speed", "CPO"): 0, ("hopper-speed", "FOCOPS"): 0,
            ("ant-speed", "PPO-L"): 0, ("ant-speed", "FOCOPS"): 0}  # ant without CPO
  colors = series_colors(series)
  assert colors[("ant-speed", "FOCOPS")] == colors[("hopper-speed", "FOCOPS")] != colors[("hopper-speed", "CPO")]
  assert len({colors[k] for k in series}) == 3


def test_figure3_colours_a_threshold_fraction_alike_across_tasks_whose_b_differ():
  series = {("hopper-speed", "b = 25% (41.6)"): 0, ("hopper-speed", "b = 50% (83.3)"): 0,
            ("swimmer-speed", "b = 25% (10.5)"): 0, ("swimmer-speed", "b = 50% (21.0)"): 0}
  colors = series_colors(series)
  assert colors[("swimmer-speed", "b = 25% (10.5)")] == colors[("hopper-speed", "b = 25% (41.6)")]
  assert colors[("swimmer-speed", "b = 50% (21.0)")] != colors[("swimmer-speed", "b = 25% (10.5)")]


def test_a_figure_rebuilt_for_one_task_keeps_the_tasks_it_draws_in_their_order(tmp_path):
  from experiments.figures import with_drawn_tasks

  assert with_drawn_tasks(str(tmp_path), "figure1", ["ant-speed"]) == ["ant-speed"]  # no figure yet
  (tmp_path / "figure1.csv").write_text("env,line,samples\nhopper-speed,CPO,2048\nhopper-speed,FOCOPS,2048\n"
                                        "swimmer-speed,CPO,2048\n")
  assert with_drawn_tasks(str(tmp_path), "figure1", ["ant-speed"]) == ["hopper-speed", "swimmer-speed", "ant-speed"]
  assert with_drawn_tasks(str(tmp_path), "figure1", ["hopper-speed"]) == ["hopper-speed", "swimmer-speed"]
