"""Sweeps over scenes, planners, seeds and conditions: the benchmark and the robustness sweep.

One concept per module, in the order a bench uses them:

* :mod:`~apfsa_mj.experiments.spec`: what a bench runs (``BenchConfig``, ``Task``);
* :mod:`~apfsa_mj.experiments.resume`: checking it, building its scenes and tasks, and
  which rows of an earlier bench in the output folder it reuses (``prepare_bench``);
* :mod:`~apfsa_mj.experiments.task`: one run: plan, exact path check, optional flight
  (``TaskRunner``; ``fly_plan`` is the only call into :mod:`apfsa_mj.flight`);
* :mod:`~apfsa_mj.experiments.executor`: where the runs execute, the one seam both
  sweeps use (``ExecutorConfig``, ``Executor``, ``open_executor``): this machine's
  worker processes or Ray, with the same rows;
* :mod:`~apfsa_mj.experiments.pool`: the local worker processes, stopping and the
  journal;
* :mod:`~apfsa_mj.experiments.ray_pool`: the Ray executor (``--executor ray``; the
  optional extra ``apfsa-mj[ray]``);
* :mod:`~apfsa_mj.experiments.table`: the CSV columns, cells and files;
* :mod:`~apfsa_mj.experiments.statistics`: confidence intervals on plain numbers (Wilson,
  percentile bootstrap, paired ratios), for the summary and any other caller;
* :mod:`~apfsa_mj.experiments.summary`: the statistics, ``paired.csv`` and ``summary.md``;
* :mod:`~apfsa_mj.experiments.bench`: ``run_bench``, which runs a prepared bench and
  writes its files (figures through :mod:`apfsa_mj.outputs.figures`);
* :mod:`~apfsa_mj.experiments.robustness`: the robustness sweep (disturbance conditions
  and their table), run through the bench's machinery.
"""
