"""Each wheel's condition from the estimator's wheel trackers, offline and live (issue #16).

The binner's trackers (:mod:`~train_rough_ros.estimation.wheels`) take out of each wheel's
estimate what repeats every revolution; :func:`wheel_conditions` turns what they learned into
each wheel's spectrum, polygon and flats (:mod:`~train_rough_ros.analysis.wheel_condition`).
Live, :class:`WheelWatch` looks again every ``period_m`` of travel and hands out each flat
once, when it is first found: an alert of kind ``wheel_flat``, never a rail defect.
"""
from typing import List, Optional, Tuple

import numpy as np

from ..analysis.wheel_condition import WheelCondition, wheel_condition
from ..estimation.wheel_flats import (circular_distance_m, Flat, SAME_FLAT_M, STRIKE_AFTER_M,
                                      STRIKE_BEFORE_M)
from ..model.vehicle import rail_of_wheel


def wheel_conditions(estimator, shortest_m: float) -> List[Tuple[int, object, WheelCondition]]:
    """``(wheel, WheelEstimate, WheelCondition)`` of every instrumented wheel, in wheel order.

    ``shortest_m``: the estimate's shortest resolved wavelength (the band's short end).
    Empty without ``wheel_separation``.
    """
    # The flats come with their landings dropped (estimation.wheel_flats.strikes_only).
    return [(wheel, estimate, wheel_condition(estimate, shortest_m))
            for wheel, estimate in sorted(estimator.wheel_estimates().items())]


class WheelWatch:
    """Live: the wheels' conditions every ``period_m``; each flat reported once (module doc)."""

    def __init__(self, estimator, shortest_m: float, period_m: float = 50.0):
        self.estimator, self.shortest_m, self.period_m = estimator, shortest_m, period_m
        self.conditions: List[Tuple[int, object, WheelCondition]] = []
        self._next_m: Optional[float] = None
        self._known: List[Tuple[int, Flat]] = []

    def update(self, chainage_m: float) -> List[Tuple[int, Flat]]:
        """Look again if ``period_m`` has passed since the last look; return new flats."""
        if not np.isfinite(chainage_m):
            return []
        if self._next_m is None:
            self._next_m = chainage_m + self.period_m
        if chainage_m < self._next_m:
            return []
        self._next_m = chainage_m + self.period_m
        self.conditions = wheel_conditions(self.estimator, self.shortest_m)
        new = []
        for wheel, _, condition in self.conditions:
            for flat in condition.flats:
                if not any(w == wheel and circular_distance_m(
                        f.chainage_m, flat.chainage_m, condition.circumference_m) < SAME_FLAT_M
                        for w, f in self._known):
                    self._known.append((wheel, flat))
                    new.append((wheel, flat))
        return new


def at_flat_strike(chainage_m: float, rail: str, conditions) -> bool:
    """Whether ``chainage_m`` on ``rail`` lies where a found flat strikes, its bins fused.

    A flat strikes every circumference from one of its strikes on; what a rail detector finds
    there is the wheel's, not the rail's (``wheel_flats.csv`` has it). From where its tracker
    left the flat's strikes out of the fusion (``masked_from_m``), the rail's other wheels
    gave the rail there: an alert there is the rail's.
    """
    for wheel, _, condition in conditions:
        if rail_of_wheel(wheel) != rail:
            continue
        c_m = condition.circumference_m
        for flat in condition.flats:
            if np.isfinite(flat.masked_from_m) and \
                    chainage_m >= flat.masked_from_m:
                continue
            after = (chainage_m - flat.chainage_m + STRIKE_BEFORE_M) % c_m - STRIKE_BEFORE_M
            if -STRIKE_BEFORE_M <= after <= STRIKE_AFTER_M:
                return True
    return False
