"""The controller table: how each controller is built, checked and tuned for a run.

Each entry of `CONTROLLERS` validates the model it needs (family, channels, rate), takes the
``--set key=value`` options into its frozen config (unknown keys are refused with the list of
known ones) and, where the controller is tuned, tunes it on the run's twin.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.config import override
from workbench.control.base import Controller, Limits
from workbench.control.dlmpc import DlmpcConfig, DlmpcController
from workbench.control.feedforward import InverseFeedforward
from workbench.control.iftsmc import IftsmcConfig, IftsmcController
from workbench.control.multistep import MultistepConfig, MultistepNmpc
from workbench.control.nmpc import NmpcConfig, NmpcController
from workbench.control.passd import PassdConfig, PassdController
from workbench.control.pid import PidConfig, PidController
from workbench.errors import ConfigError
from workbench.models.composite import InverseMotionModel
from workbench.models.gru import GruModel
from workbench.models.lagged import LaggedModel
from workbench.models.narmax import NarmaxModel
from workbench.signals import DISPLACEMENT
from workbench.tuning.iae import static_gain
from workbench.tuning.iftsmc import autotune_iftsmc
from workbench.tuning.pid import autotune_pid, rule_pid


@dataclass
class BuildContext:
    """What a controller is built from.

    ``twin()`` makes a plant to tune on (another simulator instance, or the model of a real
    stage; None for a real stage without a model); the builder records how it tuned in
    ``tuning``.
    """

    plant: Any
    reference: np.ndarray
    settle_n: int
    model: Any = None
    options: dict[str, Any] = field(default_factory=dict)
    twin: Callable[[], Any] | None = None
    tune_seed: int | None = None
    progress: Callable | None = None
    load: Callable[[str], Any] | None = None  # a model named by an option (pea_model, mfnn2)
    tuning: dict[str, Any] | None = None

    @property
    def info(self):
        return self.plant.info

    @property
    def limits(self) -> Limits:
        return Limits.of(self.plant.info)

    def config(self, base, what: str):
        """``base`` with this run's options applied (all of them: unknown keys refused)."""
        options, self.options = self.options, {}
        return override(base, options, what=what) if options else base


@dataclass(frozen=True)
class ControllerEntry:
    """A row of the table: the builder and the channel the controller tracks (known before
    it is built: a trial starts its reference where that channel rests)."""

    build: Callable[[BuildContext], Controller]
    tracks: str = DISPLACEMENT.name


def check_rate(model, info) -> None:
    """A model drives a plant only at the rate it was identified at."""
    rate = float(model.rate_hz)
    if not math.isclose(rate, info.rate_hz, rel_tol=1e-9):
        raise ConfigError(f"the model was identified at {rate:g} Hz but {info.name} runs at "
                          f"{info.rate_hz:g} Hz; pass --rate {rate:g} or identify the model "
                          "at this rate")


def check_narmax(model, info, name: str) -> None:
    """A NARMAX model from command to displacement identified at this plant's rate."""
    if model is None:
        raise ConfigError(f"the {name} controller needs --model models/NAME (an identified "
                          "NARMAX model of this plant: `workbench train narmax …`)")
    if not isinstance(model, NarmaxModel):
        raise ConfigError(f"the {name} controller predicts with a NARMAX model (`workbench "
                          f"train narmax`); this one is a {model.family} model")
    check_rate(model, info)
    roles = tuple(model.config.roles)
    if roles != ("command", "displacement"):
        raise ConfigError(f"the {name} controller needs a model from command to displacement; "
                          f"this one maps {roles[0]} to {roles[1]}")


def sensor_noise_um(info) -> float | None:
    """The displacement sensor's noise RMS a simulator declares (white noise and its ADC's
    quantisation, LSB/√12), in µm; None for a plant that does not say (a real stage)."""
    params = info.parameters
    sensor = params.get("sensor") or params.get("pea", {}).get("sensor")
    if not isinstance(sensor, dict):
        return None
    variance = sensor.get("noise_nm_rms", 0.0) ** 2 + sensor.get("lsb_nm", 0.0) ** 2 / 12.0
    return math.sqrt(variance) * 1e-3 if variance > 0 else None


PID_GAINS = ("kp", "ki")


def _pid(ctx: BuildContext) -> Controller:
    given = dict(ctx.options)
    config = ctx.config(PidConfig(), "pid")
    if set(PID_GAINS) & set(given):
        return PidController(config, ctx.limits, ctx.info.rate_hz)
    derivative = given.get("kd") != 0.0
    if ctx.twin is None:  # a real stage and no model to tune on: a safe rule instead
        tuned, ctx.tuning = rule_pid(ctx.plant, seed=ctx.tune_seed)
    else:
        on_model = not ctx.info.simulated  # a real stage, tuned on its model
        report = autotune_pid(ctx.twin, ctx.reference, seed=ctx.tune_seed,
                              settle_n=ctx.settle_n, progress=ctx.progress,
                              derivative=derivative, on_model=on_model,
                              lookahead=config.lookahead)
        if report is None:  # the model twin tracks nothing: fall back to the safe rule
            tuned, ctx.tuning = rule_pid(ctx.plant, seed=ctx.tune_seed)
            ctx.tuning["method"] = ("rule: the model twin could not be tuned on (no gains "
                                    "tracked 5× better than holding still); an integral "
                                    "loop from the stage's measured gain instead")
        else:
            tuned, ctx.tuning = report.config, report.as_dict()
    keep = {k: getattr(config, k) for k in ("n", "tracking_periods", "lookahead") if k in given}
    return PidController(dataclasses.replace(tuned, **keep), ctx.limits, ctx.info.rate_hz)


def _nmpc(ctx: BuildContext) -> Controller:
    check_narmax(ctx.model, ctx.info, "nmpc")
    config = ctx.config(NmpcConfig(noise_um=sensor_noise_um(ctx.info)), "nmpc")
    return NmpcController(ctx.model, ctx.limits, config)


def _dlmpc(ctx: BuildContext) -> Controller:
    check_narmax(ctx.model, ctx.info, "dlmpc")
    return DlmpcController(ctx.model, ctx.limits, ctx.config(DlmpcConfig(), "dlmpc"))


def _feedforward(ctx: BuildContext) -> Controller:
    if ctx.model is None:
        raise ConfigError("the feedforward controller needs --model models/NAME, an inverse "
                          "model (`workbench train gru --inverse …`)")
    if ctx.options:
        raise ConfigError(f"feedforward takes no options (got {', '.join(ctx.options)})")
    return InverseFeedforward(ctx.model, ctx.limits, ctx.info.rate_hz)


def _iftsmc(ctx: BuildContext) -> Controller:
    model = ctx.model
    if not isinstance(model, GruModel):
        raise ConfigError("the iftsmc controller needs --model models/NAME, a GRU inverse "
                          "model (`workbench train gru --inverse …`)")
    given = bool({"alpha", "lam", "K", "beta"} & set(ctx.options))
    config = ctx.config(IftsmcConfig(), "iftsmc")
    if config.tune and ctx.twin is not None:
        config, ctx.tuning = autotune_iftsmc(ctx.twin, model, ctx.reference, config,
                                             seed=ctx.tune_seed, settle_n=ctx.settle_n,
                                             given=given, progress=ctx.progress)
    return IftsmcController(model, ctx.limits, ctx.info.rate_hz, config)


def _passd(ctx: BuildContext) -> Controller:
    model, info = ctx.model, ctx.info
    config = ctx.config(PassdConfig(), "passd")
    if model is not None and not isinstance(model, InverseMotionModel):
        raise ConfigError("passd takes --model models/NAME of an inverse-motion pair (F, F⁻¹: "
                          "`workbench train inverse …`), or no model; a stack model for its "
                          "DL-MPC goes in --set pea_model=models/NAME")
    if model is not None:
        check_rate(model, info)
    if not info.simulated:
        raise ConfigError("passd measures the stack's static gain on a simulator twin; it does "
                          "not run on a real device yet")
    gain = static_gain(ctx.twin(), ctx.tune_seed)
    stack = None
    if config.pea_model:
        pea = ctx.load(config.pea_model)
        check_narmax(pea, info, "passd (its DL-MPC)")
        stack = DlmpcController(pea, ctx.limits, DlmpcConfig())
    ctx.tuning = {"stack_gain_um_per_v": gain, "method": "static gain on a twin"}
    return PassdController(ctx.limits, info.rate_hz, config, gain_um_per_v=gain,
                           motion=model, stack=stack)


def _multistep(ctx: BuildContext) -> Controller:
    model, info = ctx.model, ctx.info
    if model is None:
        raise ConfigError("nmpc-multistep needs --model models/NAME, a multi-step NARMAX model "
                          "(`workbench train multistep …`)")
    check_rate(model, info)
    config = ctx.config(MultistepConfig(noise_um=sensor_noise_um(info)), "nmpc-multistep")
    mfnn2 = None
    if config.mfnn2:
        mfnn2 = ctx.load(config.mfnn2)
        if not (isinstance(mfnn2, LaggedModel) and mfnn2.family == "feedforward"):
            raise ConfigError(f"mfnn2={config.mfnn2} is a {mfnn2.family} model; MFNN2 is a "
                              "`workbench train feedforward` model")
        check_rate(mfnn2, info)
    return MultistepNmpc(model, ctx.limits, config, mfnn2)


CONTROLLERS: dict[str, ControllerEntry] = {
    "pid": ControllerEntry(_pid), "nmpc": ControllerEntry(_nmpc),
    "dlmpc": ControllerEntry(_dlmpc), "feedforward": ControllerEntry(_feedforward),
    "iftsmc": ControllerEntry(_iftsmc),
    "passd": ControllerEntry(_passd, tracks=PassdController.tracks),
    "nmpc-multistep": ControllerEntry(_multistep),
}


def entry(name: str) -> ControllerEntry:
    """The table row of controller ``name``; unknown names refused with the known ones."""
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]


def build_controller(name: str, ctx: BuildContext) -> Controller:
    """Build controller ``name`` for ``ctx`` (tuning it where it is tuned); ``ctx.tuning``
    then says how."""
    return entry(name).build(ctx)
