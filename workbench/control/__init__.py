"""Controllers: one interface (`workbench.control.base.Controller`), live and in replay.

`make_controller` chooses from the visible table `CONTROLLERS`. Each entry validates the model
it needs (family, channels, rate) and takes ``options`` (``--set key=value``) into its frozen
config; unknown keys are refused with the list of known ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from workbench.config import override
from workbench.control.base import Controller, Limits
from workbench.control.dlmpc import DlmpcConfig, DlmpcController
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError

__all__ = ["CONTROLLERS", "Controller", "Limits", "make_controller", "check_model"]


def check_model(model, info, name: str) -> None:
    """A model may drive ``name`` on this plant only if it was identified at its rate and on
    its channels."""
    if model is None:
        raise ConfigError(f"the {name} controller needs --model models/NAME (an identified "
                          "NARMAX model of this plant: `workbench train narmax …`)")
    rate = float(model.rate_hz)
    if not math.isclose(rate, info.rate_hz, rel_tol=1e-9):
        raise ConfigError(f"the model was identified at {rate:g} Hz but {info.name} runs at "
                          f"{info.rate_hz:g} Hz; pass --rate {rate:g} or identify the model "
                          "at this rate")
    roles = tuple(model.config.roles)
    if roles != ("command", "displacement"):
        raise ConfigError(f"the {name} controller needs a model from command to displacement; "
                          f"this one maps {roles[0]} to {roles[1]}")


def _pid(ctx: dict) -> Controller:
    info, options = ctx["plant"].info, ctx["options"]
    limits = Limits.of(info)
    given = {k: options.pop(k) for k in list(options) if k in ("kp", "ki", "kd", "n",
                                                                 "tracking_periods")}
    if options:
        raise ConfigError(f"pid takes --set kp=, ki=, kd=, n=, tracking_periods= "
                          f"(unknown: {', '.join(options)})")
    if {"kp", "ki"} & set(given):
        config = PidConfig(**given)
        ctx["tuning"] = None
    elif ctx["twin"] is None:  # a real stage and no model to tune on: a safe rule instead
        from workbench.control.tuning import rule_pid

        config, ctx["tuning"] = rule_pid(ctx["plant"], seed=ctx["tune_seed"])
    else:
        from workbench.control.tuning import autotune_pid

        report = autotune_pid(ctx["twin"], ctx["reference"], seed=ctx["tune_seed"],
                              settle_n=ctx["settle_n"], progress=ctx.get("progress"),
                              derivative=given.pop("kd", None) != 0.0)
        config = PidConfig(kp=report.config.kp, ki=report.config.ki, kd=report.config.kd,
                           **given)
        ctx["tuning"] = report.as_dict()
    pid = PidController(config, limits, info.rate_hz)
    return pid


def _nmpc(ctx: dict) -> Controller:
    info = ctx["plant"].info
    check_model(ctx["model"], info, "nmpc")
    config = override(NmpcConfig(), ctx.pop_options(), what="nmpc") if ctx["options"] else \
        NmpcConfig()
    return NmpcController(ctx["model"], Limits.of(info), config)


def _dlmpc(ctx: dict) -> Controller:
    info = ctx["plant"].info
    check_model(ctx["model"], info, "dlmpc")
    config = override(DlmpcConfig(), ctx.pop_options(), what="dlmpc") if ctx["options"] else \
        DlmpcConfig()
    return DlmpcController(ctx["model"], Limits.of(info), config)


def _feedforward(ctx: dict) -> Controller:
    from workbench.control.feedforward import InverseFeedforward

    info, model = ctx["plant"].info, ctx["model"]
    if model is None:
        raise ConfigError("the feedforward controller needs --model models/NAME, an inverse "
                          "model (`workbench train gru --inverse …`)")
    if not math.isclose(float(model.rate_hz), info.rate_hz, rel_tol=1e-9):
        raise ConfigError(f"the model was identified at {model.rate_hz:g} Hz but {info.name} "
                          f"runs at {info.rate_hz:g} Hz")
    if ctx["options"]:
        raise ConfigError(f"feedforward takes no options (got {', '.join(ctx['options'])})")
    return InverseFeedforward(model, Limits.of(info))


CONTROLLERS: dict[str, Callable[[dict], Controller]] = {
    "pid": _pid, "nmpc": _nmpc, "dlmpc": _dlmpc, "feedforward": _feedforward,
}


class _Context(dict):
    def pop_options(self) -> dict:
        options, self["options"] = self["options"], {}
        return options


def make_controller(name: str, *, plant, reference: np.ndarray, settle_n: int,
                    model=None, options: dict[str, Any] | None = None,
                    twin: Callable[[], object] | None = None, tune_seed: int | None = None,
                    progress: Callable | None = None) -> tuple[Controller, dict]:
    """Build controller ``name`` for ``plant`` and the full ``reference`` it will track.

    ``twin()`` makes a plant to tune on (PID); returns the controller and a record of how it
    was set up (tuning results) for the session log.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    ctx = _Context(plant=plant, reference=reference, settle_n=settle_n, model=model,
                   options=dict(options or {}), twin=twin, tune_seed=tune_seed,
                   progress=progress)
    controller = CONTROLLERS[name](ctx)
    return controller, {"name": name, "tuning": ctx.get("tuning")}
