"""How old a cloud may be, and how much margin its age costs.

Points carry no velocity. Whatever the camera saw may have moved since the
cloud's stamp at up to ``max_obstacle_speed`` ``v``, so a clearance to a
cloud of age ``a`` is kept ``v · a`` larger (plus ``v · T`` for the time
``T`` the command will act, the filter's horizon, which it already adds for
moving primitives as a pair offset)::

    margin(a) = v · (a + T)

A configured cloud that never arrived is ``waiting``; one older than
``cloud_timeout`` is ``stale`` (nav2 collision monitor's ``source_timeout``:
old data stops the robot; 0 disables the check). The filter sends zero in
both cases, with the reason.

ISO/TS 15066 speed and separation monitoring (after ISO 13855) asks for a
protective separation distance

    S_p = v_h (T_r + T_s) + v_r T_r + S_s + C + Z_d + Z_r

with ``v_h`` the human's speed (1.6 m/s by default: the conservative
setting for ``max_obstacle_speed`` when people share the cell), ``v_r`` the
robot's speed towards them, ``T_r`` the system's reaction time (here: the
cloud's age plus one tick), ``T_s`` the robot's stopping time, ``S_s`` its
stopping distance, ``C`` the intrusion distance (reach past the sensed
surface), and ``Z_d``, ``Z_r`` the sensing and robot position
uncertainties. :func:`protective_separation` evaluates it; the filter's own
terms map as: ``v · (a + T)`` covers ``v_h (T_r + T_s)`` when ``T`` includes
the stopping time, the barrier keeps the arm's own ``v_r`` term, the voxel's
half-diagonal and ``padding`` belong to ``Z_d``.
"""

from __future__ import annotations

import math

#: ISO/TS 15066's default human approach speed (m/s).
HUMAN_SPEED = 1.6


def cloud_state(now: float, stamp: float | None, timeout: float) -> str:
    """``'waiting'`` (never received), ``'stale'`` (older than ``timeout``;
    ``timeout == 0`` disables the check) or ``'fresh'``."""
    if stamp is None:
        return "waiting"
    if timeout > 0 and now - stamp > timeout:
        return "stale"
    return "fresh"


def age_margin(age: float, max_obstacle_speed: float, horizon: float = 0.0) -> float:
    """``v · (age + horizon)`` (m): how far a cloud point may have moved.

    Raises ValueError for a negative speed or a non-finite age (a stamp in the
    future counts as age 0: clocks of two machines differ by a little)."""
    if not max_obstacle_speed >= 0 or not horizon >= 0:
        raise ValueError(f"max_obstacle_speed {max_obstacle_speed} and horizon {horizon} "
                         "must be >= 0")
    if not math.isfinite(age):
        raise ValueError(f"cloud age {age} is not finite")
    return max_obstacle_speed * (max(age, 0.0) + horizon)


def protective_separation(v_robot: float, t_reaction: float, t_stop: float,
                          s_stop: float, v_human: float = HUMAN_SPEED,
                          intrusion: float = 0.0, z_sensing: float = 0.0,
                          z_robot: float = 0.0) -> float:
    """ISO/TS 15066's ``S_p`` (m), see the module docstring for the terms."""
    terms = (v_robot, t_reaction, t_stop, s_stop, v_human, intrusion, z_sensing, z_robot)
    if any(not (x >= 0) for x in terms):
        raise ValueError("protective separation: every term must be >= 0")
    return (v_human * (t_reaction + t_stop) + v_robot * t_reaction + s_stop + intrusion
            + z_sensing + z_robot)
