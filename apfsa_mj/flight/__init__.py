"""The closed loop: guidance -> cascaded PD -> MuJoCo, one concept per module.

* ``config``: :class:`FlightConfig` (rates, goal tolerance, margins, gains) and where it
  comes from (the scene's ``"flight"`` section);
* ``view``: the scene as planning and guidance see it (safety margin, movers' reach);
* ``guidance``: field guidance (a reactive planner's stepper online) and path tracking
  behind one interface; ``tracking``: the path tracker;
* ``reference``: the reference generator between guidance and the PD (jerk-limited by
  Ruckig, or the guidance's target as it is) and the jerk-limited stopping distance;
* ``loop``: :class:`Flight`, the loop's named steps (control tick, physics step,
  termination, finish) and the end reasons;
* ``energy``: rotor power by momentum theory;
* ``log``: what a flight records; ``metrics``: ``metrics.json`` from the log;
  ``quality``: the flight-quality figures (accelerations, jerk, body rate, motors at a
  limit, lowest height);
  ``result``: the flight's result and its progress reports.

Planning, flying and writing the run folder together are :func:`apfsa_mj.run.fly.fly`.
"""
