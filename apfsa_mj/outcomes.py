"""Why a plan or a flight ended: the one set of end reasons of apfsa-mj.

The texts are part of the output formats: a planner's reason is ``plan.json``'s
``reason`` (and ``metrics.json``'s ``plan_reason``), a flight's is ``metrics.json``'s
``end_reason``. Planners (:mod:`apfsa_mj.planners`) and the flight loop
(:mod:`apfsa_mj.flight.loop`) both take them from here, so that "reached goal" and
"energy budget exceeded" mean the same thing in both.

=============================  ==========================================================
constant                       the plan or flight ended because ...
=============================  ==========================================================
:data:`REACHED`                it reached the goal (a flight: within the goal tolerance
                               and slower than the goal speed)
:data:`ENERGY_EXCEEDED`        the energy of eq. (5) would pass (plan) or passed
                               (flight) the budget ``W_max``
:data:`STUCK`                  a potential-field planner sat in a local minimum
:data:`BLOCKED`                a potential-field planner's next step would collide
:data:`STEP_BUDGET`            a potential-field planner used up its step budget
:data:`TEMPERATURE_EXHAUSTED`  the SA escape cooled below its final temperature
:data:`NO_PATH`                a search planner (A*, OMPL) found no path
:data:`TIME_BUDGET`            a search planner ran out of its time budget
:func:`mover_in_the_way`       the path, at its own times, meets a moving sphere (a
                               static planner's path that no speed profile clears, or
                               any planner's path failing the timed check)
:data:`COLLISION`              a contact sensor fired (tree, ground or moving sphere)
:data:`TERRAIN_COLLISION`      the contact sensor of the terrain fired (and no other)
:data:`NO_FLY`                 a distance sensor to a no-fly sphere went negative
:data:`LEFT_BOUNDS`            the UAV's centre left the scene's bounds
:data:`BELOW_FLOOR`            the UAV's centre sank more than ``floor_tolerance_m``
                               below the flight's floor (``min_agl_m``)
:data:`TIME_LIMIT`             simulated time passed the flight's time limit
:data:`DIVERGED`               the physics diverged (a MuJoCo warning, a non-finite
                               state or motor command)
:data:`INTERRUPTED`            the caller asked the flight to stop (Ctrl-C, SIGTERM)
:func:`planner_stopped`        the online planner stopped a guided flight
                               (``"planner: <its reason>"``)
:func:`no_plan`                a tracked flight had no path to track
                               (``"no plan: <the planner's reason>"``)
=============================  ==========================================================

Planners may also give free text for anything else.
"""

from __future__ import annotations

# Plans and flights.
REACHED = "reached goal"
ENERGY_EXCEEDED = "energy budget exceeded"

# Plans (potential-field planners).
STUCK = "stuck in local minimum"
BLOCKED = "next step would collide"
STEP_BUDGET = "step budget exhausted"
TEMPERATURE_EXHAUSTED = "SA temperature exhausted"

# Plans (search planners).
NO_PATH = "no path found"
TIME_BUDGET = "time budget exhausted"

# Plans (any planner): the timed check with the moving spheres.
MOVER_IN_THE_WAY = "moving sphere in the way"

# Flights.
COLLISION = "collision"
TERRAIN_COLLISION = "terrain collision"
NO_FLY = "no-fly violation"
LEFT_BOUNDS = "left bounds"
BELOW_FLOOR = "below minimum height"
TIME_LIMIT = "time limit"
DIVERGED = "simulation diverged"
INTERRUPTED = "interrupted"


def planner_stopped(status: str) -> str:
    """The end reason of a guided flight whose online planner stopped with ``status``."""
    return f"planner: {status}"


def no_plan(reason: str) -> str:
    """The end reason of a tracked flight whose planner found no path (``reason``)."""
    return f"no plan: {reason}"


def mover_in_the_way(detail: str) -> str:
    """The reason of a plan whose path meets a moving sphere at its own times.

    ``detail`` names the sphere and the time (``"moving sphere 2 at t = 14.20 s, ..."``).
    """
    return f"{MOVER_IN_THE_WAY}: {detail}"
