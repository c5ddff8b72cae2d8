"""The filter's settings, apart from the model (the physics): what a method switches on, and how
the unscented transform, the noise adaptation, the mode pruning and the particle selection are
tuned. As dynamax keeps ``UKFHyperParams`` apart from the model's parameters.

A model file's ``filter`` section gives the tuning it was made with (``model_file``: the
model's ``filter_defaults``); ``estimators.make_estimator`` puts it, with its overrides, into
the :class:`FilterConfig` that every step function receives. No step function reads a
setting off the model.
"""
from __future__ import annotations

from dataclasses import dataclass

from .resampling import SCHEMES

RESAMPLING = ("optimal", *SCHEMES)  # the particle bank's own selection, then the registry's schemes


@dataclass(frozen=True)
class FilterSettings:
    """The filter's tuning (a model file's ``filter`` section; its defaults here)."""

    alpha: float = 1.0  # sigma-point spread of the unscented transform (> 0; sigma_points.py)
    beta: float = 2.0  # prior knowledge of the distribution in the centre weight (2: Gaussian)
    kappa: float = 0.0  # secondary scaling; n + lambda = alpha^2 (n + kappa) must be > 0
    forgetting_factor: float = 0.99  # VB fading memory per update of a row, in (0, 1] (noise.py)
    prior_strength: float = 2.0  # weight [measurements] of the model's R0 in the VB prior
    velocity_noise_window: float = 100.0  # [velocity samples] behind the adaptive input noise
    mode_epsilon: float = 1e-6  # a Gaussian bank skips modes predicted less probable (imm.py)
    resampling: str = "optimal"  # one of RESAMPLING: the particle bank's selection (rbpf.py)


@dataclass(frozen=True)
class FilterConfig:
    """What the method switches on, and the tuning: ``particles``, the budget of mode histories
    of a particle bank (None: a Gaussian bank, one filter per mode); ``adaptive``: noise
    adaptation (VB R, the velocity noise); ``constant_rates``: constant-rate (IMM) transitions
    instead of the guards."""

    method: str
    particles: int | None
    adaptive: bool
    constant_rates: bool
    settings: FilterSettings
