"""One run of apfsa-mj: plan, fly the plan in MuJoCo, write the run folder.

``fly`` (:mod:`apfsa_mj.run.fly`) ties the layers below together: the planner
(:mod:`apfsa_mj.planners`), the closed-loop flight (:mod:`apfsa_mj.flight`) and the run
folder (:mod:`apfsa_mj.outputs`). Its output options and hooks are grouped in
:mod:`apfsa_mj.run.options`.
"""
