"""
A real-time loop that is late: the controller answers every m-th state, d periods late.

The real-time arm_sim steps every dt with the latest command it has (zero-order hold); a
controller that is starved of CPU answers only some states, and its answers arrive some
periods after their state.  :func:`run_late_loop` closes that loop headless through
:class:`.step.ControllerStep` (the controller node's tick logic, with its loop-delay
watch, :mod:`.loop_delay`), on the scenario's plant (RK4, its torque limit), handing each
answered state the torque applied over the last step as its ``effort``, as arm_sim does.
``nnftsmc loop-delay`` (:mod:`nnftsmc_ros.tools.loop_delay_bench`) prints the table of
``doc/fleet.md`` (*Loop delay*) from it.
"""

from dataclasses import dataclass

import numpy as np

from .controllers import DEFAULT_GAINS, validate_gains
from .simulate import build_plant
from .step import ControllerStep
from ..names import JOINT_NAMES


@dataclass
class LateLoopResult:
    """Peak |tau| (N m), RMS position error per joint over the last 2/3 (rad), the step."""

    peak_torque: float
    rms_error: np.ndarray
    step: ControllerStep


def run_late_loop(scenario, law, every=1, late=0, max_loop_delay=0.0, seconds=3.0,
                  compensator=None):
    """
    Run ``law`` answering every ``every``-th state, each answer ``late`` periods late.

    ``every`` = 1, ``late`` = 0 is the on-time loop (lockstep's, and run_episode's); the
    answer to state k is held from step k + late on until the next one arrives.  Returns a
    :class:`LateLoopResult` (the step's ``loop`` holds the measured delays, hand-overs).
    """
    every, late = max(1, int(every)), max(0, int(late))
    gains = {name: validate_gains(name) for name in DEFAULT_GAINS}
    step = ControllerStep(scenario, law, gains, compensator, max_loop_delay=max_loop_delay)
    plant = build_plant(scenario)
    held, applied, pending, peak, errors = (0.0, 0.0), (0.0, 0.0), None, 0.0, []
    n = int(round(seconds / scenario.dt))
    for k in range(n):
        x = plant.x
        if k % every == 0:
            answer = step.step(JOINT_NAMES, (x[0], x[1]), (x[2], x[3]), k,
                               effort=list(applied) if k else [])
            peak = max(peak, abs(answer.tau[0]), abs(answer.tau[1]))
            pending = (k + late, answer.tau)
            if k >= n // 3:
                qd = step.reference[0]
                errors.append((x[0] - qd[0], x[1] - qd[1]))
        if pending is not None and k >= pending[0]:
            held, pending = pending[1], None
        applied = plant.step(*held)
    return LateLoopResult(float(peak), np.sqrt(np.mean(np.square(errors), axis=0)), step)
