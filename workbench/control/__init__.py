"""Controllers: one interface (`workbench.control.base.Controller`), live and in replay.

`make_controller` chooses from the visible table `CONTROLLERS`. Each entry validates the model
it needs (family, channels, rate) and takes ``options`` (``--set key=value``) into its frozen
config; unknown keys are refused with the list of known ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from workbench.config import override
from workbench.control.base import Controller, Limits
from workbench.control.dlmpc import DlmpcConfig, DlmpcController
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.control.passd import PassdConfig, PassdController
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError

__all__ = ["CONTROLLERS", "TRACKS", "Controller", "Limits", "make_controller", "check_model"]

# what a controller makes follow the reference when it is not the stack's displacement (a trial
# needs it before the controller exists, to start the reference where that channel rests)
TRACKS = {"passd": PassdController.tracks}


def check_model(model, info, name: str) -> None:
    """A model may drive ``name`` on this plant only if it was identified at its rate and on
    its channels."""
    if model is None:
        raise ConfigError(f"the {name} controller needs --model models/NAME (an identified "
                          "NARMAX model of this plant: `workbench train narmax …`)")
    _check_rate(model, info)
    roles = tuple(model.config.roles)
    if roles != ("command", "displacement"):
        raise ConfigError(f"the {name} controller needs a model from command to displacement; "
                          f"this one maps {roles[0]} to {roles[1]}")


def _check_rate(model, info) -> None:
    rate = float(model.rate_hz)
    if not math.isclose(rate, info.rate_hz, rel_tol=1e-9):
        raise ConfigError(f"the model was identified at {rate:g} Hz but {info.name} runs at "
                          f"{info.rate_hz:g} Hz; pass --rate {rate:g} or identify the model "
                          "at this rate")


def _pid(ctx: dict) -> Controller:
    info, options = ctx["plant"].info, ctx["options"]
    limits = Limits.of(info)
    given = {k: options.pop(k) for k in list(options) if k in ("kp", "ki", "kd", "n",
                                                                 "tracking_periods",
                                                                 "lookahead")}
    if options:
        raise ConfigError(f"pid takes --set kp=, ki=, kd=, n=, tracking_periods=, lookahead= "
                          f"(unknown: {', '.join(options)})")
    if {"kp", "ki"} & set(given):
        config = PidConfig(**given)
        ctx["tuning"] = None
        return PidController(config, limits, info.rate_hz)
    derivative = given.pop("kd", None) != 0.0
    if ctx["twin"] is None:  # a real stage and no model to tune on: a safe rule instead
        from workbench.control.tuning import rule_pid

        config, ctx["tuning"] = rule_pid(ctx["plant"], seed=ctx["tune_seed"])
    else:
        from workbench.control.tuning import autotune_pid

        on_model = not ctx["plant"].info.simulated  # a real stage, tuned on its model
        report = autotune_pid(ctx["twin"], ctx["reference"], seed=ctx["tune_seed"],
                              settle_n=ctx["settle_n"], progress=ctx.get("progress"),
                              derivative=derivative, on_model=on_model,
                              lookahead=int(given.get("lookahead", 0)))
        if report is None:  # the model twin tracks nothing: fall back to the safe rule
            from workbench.control.tuning import rule_pid

            config, ctx["tuning"] = rule_pid(ctx["plant"], seed=ctx["tune_seed"])
            ctx["tuning"]["method"] = ("rule: the model twin could not be tuned on (no gains "
                                       "tracked 5× better than holding still); an integral "
                                       "loop from the stage's measured gain instead")
        else:
            config = report.config
            ctx["tuning"] = report.as_dict()
    config = dataclasses.replace(config, **given)  # n, tracking_periods, lookahead
    pid = PidController(config, limits, info.rate_hz)
    return pid


def _mpc(name: str, config_cls, controller_cls) -> Callable[[dict], Controller]:
    """NMPC and DL-MPC: a NARMAX model of this plant, options into the frozen config."""
    def build(ctx: dict) -> Controller:
        info = ctx["plant"].info
        check_model(ctx["model"], info, name)
        options = ctx.pop_options()
        noise = sensor_noise_um(info)
        base = config_cls(noise_um=noise) if config_cls is NmpcConfig else config_cls()
        config = override(base, options, what=name) if options else base
        return controller_cls(ctx["model"], Limits.of(info), config)
    return build


def sensor_noise_um(info) -> float | None:
    """The displacement sensor's noise RMS a simulator declares (white noise and its ADC's
    quantisation, LSB/√12), in µm; None for a plant that does not say (a real stage)."""
    params = info.parameters
    sensor = params.get("sensor") or params.get("pea", {}).get("sensor")
    if not isinstance(sensor, dict):
        return None
    variance = sensor.get("noise_nm_rms", 0.0) ** 2 + sensor.get("lsb_nm", 0.0) ** 2 / 12.0
    return math.sqrt(variance) * 1e-3 if variance > 0 else None


def _feedforward(ctx: dict) -> Controller:
    from workbench.control.feedforward import InverseFeedforward

    info, model = ctx["plant"].info, ctx["model"]
    if model is None:
        raise ConfigError("the feedforward controller needs --model models/NAME, an inverse "
                          "model (`workbench train gru --inverse …`)")
    if ctx["options"]:
        raise ConfigError(f"feedforward takes no options (got {', '.join(ctx['options'])})")
    return InverseFeedforward(model, Limits.of(info), info.rate_hz)


def _iftsmc(ctx: dict) -> Controller:
    from workbench.control.iftsmc import IftsmcConfig, IftsmcController, autotune_iftsmc

    info, model = ctx["plant"].info, ctx["model"]
    if model is None:
        raise ConfigError("the iftsmc controller needs --model models/NAME, a GRU inverse "
                          "model (`workbench train gru --inverse …`)")
    options = ctx.pop_options()
    config = override(IftsmcConfig(), options, what="iftsmc") if options else IftsmcConfig()
    if config.tune and ctx["twin"] is not None:
        given = bool({"alpha", "lam", "K", "beta"} & set(options))
        config, ctx["tuning"] = autotune_iftsmc(ctx["twin"], model, ctx["reference"], config,
                                                seed=ctx["tune_seed"], settle_n=ctx["settle_n"],
                                                given=given, progress=ctx.get("progress"))
    return IftsmcController(model, Limits.of(info), info.rate_hz, config)


def _passd(ctx: dict) -> Controller:
    from workbench.control.tuning import static_gain

    info, model = ctx["plant"].info, ctx["model"]
    options = ctx.pop_options()
    config = override(PassdConfig(), options, what="passd") if options else PassdConfig()
    if model is not None and getattr(model, "family", None) != "inverse":
        raise ConfigError("passd takes --model models/NAME of an inverse-motion pair (F, F⁻¹: "
                          "`workbench train inverse …`), or no model; a stack model for its "
                          "DL-MPC goes in --set pea_model=models/NAME")
    if model is not None:
        _check_rate(model, info)
    if not ctx["plant"].info.simulated:
        raise ConfigError("passd measures the stack's static gain on a simulator twin; it does "
                          "not run on a real device yet")
    twin = ctx["twin"]()
    gain = static_gain(twin, ctx["tune_seed"])
    stack = None
    if config.pea_model:
        from workbench.models.artifacts import load

        pea = load(config.pea_model)
        check_model(pea, info, "passd (its DL-MPC)")
        stack = DlmpcController(pea, Limits.of(info), DlmpcConfig())
    ctx["tuning"] = {"stack_gain_um_per_v": gain, "method": "static gain on a twin"}
    return PassdController(Limits.of(info), info.rate_hz, config, gain_um_per_v=gain,
                           motion=model, stack=stack)


def _multistep(ctx: dict) -> Controller:
    from workbench.control.multistep import MultistepConfig, MultistepNmpc

    info, model = ctx["plant"].info, ctx["model"]
    if model is None:
        raise ConfigError("nmpc-multistep needs --model models/NAME, a multi-step NARMAX model "
                          "(`workbench train multistep …`)")
    _check_rate(model, info)
    options = ctx.pop_options()
    config = override(MultistepConfig(), options, what="nmpc-multistep") if options else \
        MultistepConfig()
    mfnn2 = None
    if config.mfnn2:
        from workbench.models.artifacts import load

        mfnn2 = load(config.mfnn2)
        if mfnn2.family != "feedforward":
            raise ConfigError(f"mfnn2={config.mfnn2} is a {mfnn2.family} model; MFNN2 is a "
                              "`workbench train feedforward` model")
        _check_rate(mfnn2, info)
    return MultistepNmpc(model, Limits.of(info), config, mfnn2)


CONTROLLERS: dict[str, Callable[[dict], Controller]] = {
    "pid": _pid, "nmpc": _mpc("nmpc", NmpcConfig, NmpcController),
    "dlmpc": _mpc("dlmpc", DlmpcConfig, DlmpcController), "feedforward": _feedforward,
    "iftsmc": _iftsmc, "passd": _passd, "nmpc-multistep": _multistep,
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
