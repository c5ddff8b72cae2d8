"""The known-mode bound of a hybrid filter: the product's Gaussian filter told the true mode.

The usual bound for hybrid systems (the filter that knows the mode sequence): before each step
the bank is set to the true mode of the step's end time, with the fused state and covariance,
and the model's transitions are switched off, so the step runs that one mode's SR-UKF. It uses
the same process and measurement models, noise and inputs as the filters it bounds, so the gap
to it is the price of not knowing the modes.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from shepf_ros.core import imm
from shepf_ros.core.estimators import HybridEstimator, make_estimator
from shepf_ros.core.hybrid_model import HybridModel
from shepf_ros.core.linalg import chol_psd
from shepf_ros.core.types import Estimate, Measurement


class KnownModeEstimator(HybridEstimator):
    """A non-adaptive Gaussian estimator whose mode is ``mode_at(t)`` (index, model order)."""

    def __init__(self, base: HybridEstimator, mode_at: Callable[[float], int]):
        still = dataclasses.replace(base.model, guards=(), lateral_guards=(), vertical_guards=(),
                                    imm_rates=None)
        super().__init__(still, base.cfg, base.rng, base.datum)
        self.mode_at = mode_at

    def step(self, t: float, u, y: Measurement | None = None, gate: float | None = None,
             held_s: float = 0.0, span_s: float = 0.0) -> Estimate:
        if self.state is not None:
            M = len(self.model.modes)
            alpha = np.zeros(M)
            alpha[int(self.mode_at(t))] = 1.0
            x = np.broadcast_to(self.state.x, (M, self.state.x.size)).copy()
            S = np.broadcast_to(chol_psd(self.state.P), (M,) + self.state.P.shape).copy()
            self.state = self.state._replace(bank=imm.GaussianBank(x, S, alpha, alpha > 0))
        return super().step(t, u, y, gate, held_s, span_s)


def known_mode_factory(mode_at: Callable[[float], int]):
    """An ``estimator_factory`` (signature of ``make_estimator``) building the known-mode bound
    from the non-adaptive SR-UKF of the same model, whatever method is asked for."""

    def factory(model: HybridModel, method: str = "sr_ukf", **kwargs):
        kwargs.pop("particles", None)
        return KnownModeEstimator(make_estimator(model, "sr_ukf", **kwargs), mode_at)

    return factory
