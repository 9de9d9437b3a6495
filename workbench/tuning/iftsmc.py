"""IAE tuning of the IFTSMC gains α, λ, K, β on a twin (`003_…`: "online tuning … based on the
IAE"), from gains the user gives or from the plant-scaled start."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from workbench.control.base import Limits
from workbench.control.iftsmc import IftsmcConfig, IftsmcController, plant_scaled_start
from workbench.errors import ConfigError
from workbench.signals import TRUE_DISPLACEMENT
from workbench.tuning.iae import static_gain, tune_iae

# The IAE is taken on the twin's true position where it has one (a simulator): on the measured
# one a loop that follows the gauge's noise scores better while it shakes the stage more.
TRUTH = TRUE_DISPLACEMENT.name


def autotune_iftsmc(make_twin, model, reference: np.ndarray, config: IftsmcConfig, *,
                    seed: int | None, settle_n: int = 0, max_evals: int = 160,
                    given: bool = False, progress=None) -> tuple[IftsmcConfig, dict]:
    """α, λ, K, β by IAE on a twin (`tune_iae`): from ``config``'s values when the user
    ``given`` them, else from `plant_scaled_start`."""
    twin = make_twin()
    info = twin.info
    limits = Limits.of(info)
    if given:
        start = np.array([config.alpha, config.lam, config.K, config.beta])
    else:
        plant2 = model.second_order if config.equivalent else {}
        start = plant_scaled_start(static_gain(twin, seed), config,
                                   info.command_max_v - info.command_min_v,
                                   k_over_d=plant2.get("k_over_d", 0.0),
                                   b_over_d=plant2.get("b_over_d", 0.0))
    if np.any(start <= 0):
        raise ConfigError("tuning iftsmc needs α, λ, K and β > 0 to start from")

    def build(params: np.ndarray) -> IftsmcController:
        tuned = replace(config, alpha=params[0], lam=params[1], K=params[2], beta=params[3])
        return IftsmcController(model, limits, info.rate_hz, tuned)

    best, cost, evals, _ = tune_iae(twin, reference, build, np.log10(start), seed=seed,
                                 settle_n=settle_n, max_evals=max_evals, score=TRUTH,
                                 progress=progress)
    tuned = config if best is None else replace(config, alpha=float(best[0]),
                                                lam=float(best[1]), K=float(best[2]),
                                                beta=float(best[3]))
    return tuned, {"alpha": tuned.alpha, "lam": tuned.lam, "K": tuned.K, "beta": tuned.beta,
                   "iae": cost, "evaluations": evals, "start": start.tolist()}
