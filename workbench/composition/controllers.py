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
from workbench.tuning.ensemble import EnsembleSpec
from workbench.tuning.pid import autotune_pid, autotune_pid_iae, rule_pid
from workbench.tuning.relay import relay_pid
from workbench.tuning.verify import verify_pid


@dataclass
class BuildContext:
    """What a controller is built from.

    ``twin()`` makes a plant to tune on (another simulator instance, or the model of a real
    stage; None for a real stage without a model); the builder records how it tuned in
    ``tuning``. ``latency_periods`` is the readings' latency in control periods
    (`workbench.composition.latency`): the controllers that aim the stage take it.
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
    latency_periods: float = 0.0
    model_residual_um: float | None = None  # the model's free-run error on its validation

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
TUNERS = ("robust", "iae", "relay")
VERIFY = ("auto", "true", "false")


@dataclass(frozen=True)
class PidTuning:
    """How the PID gets its gains (``--set tuner=… verify=… gain_margin=…
    phase_margin_deg=…``): ``robust`` (the ensemble tuner with margins), ``iae`` (the twin's
    IAE alone, no margins) or ``relay`` (an Åström–Hägglund relay experiment on the plant
    itself); ``verify`` runs a low-amplitude check with the gains ramped up on the plant
    before the trial (``auto``: tuned gains on a real device; gains the user gives with
    ``--set kp=… ki=…`` are taken as given unless ``verify=true``)."""

    tuner: str = "robust"
    verify: str = "auto"
    gain_margin: float = 2.0
    phase_margin_deg: float = 40.0

    def __post_init__(self) -> None:
        if self.tuner not in TUNERS:
            raise ConfigError(f"pid tuner={self.tuner!r}: choose {', '.join(TUNERS)}")
        if str(self.verify).lower() not in VERIFY:
            raise ConfigError(f"pid verify={self.verify!r}: choose {', '.join(VERIFY)}")
        if not (self.gain_margin >= 1.0 and 0.0 <= self.phase_margin_deg < 90.0):
            raise ConfigError(f"pid margins: gain_margin ≥ 1 and 0 ≤ phase_margin_deg < 90, "
                              f"got {self.gain_margin}, {self.phase_margin_deg}")

    def verifies(self, simulated: bool, tuned: bool) -> bool:
        v = str(self.verify).lower()
        return v == "true" or (v == "auto" and tuned and not simulated)


def _pid_tuning(ctx: BuildContext) -> PidTuning:
    """The tuning options, taken out of ``ctx.options`` (the rest configure the PID)."""
    names = {f.name for f in dataclasses.fields(PidTuning)}
    mine = {k: ctx.options.pop(k) for k in list(ctx.options) if k in names}
    return override(PidTuning(), mine, what="pid") if mine else PidTuning()


def _tune_pid(ctx: BuildContext, how: PidTuning, config: PidConfig, derivative: bool
              ) -> tuple[PidConfig, dict]:
    """Gains from the chosen tuner (or the safe rule where nothing can be tuned on)."""
    if how.tuner == "relay":
        return relay_pid(ctx.plant, ctx.reference[ctx.settle_n:], seed=ctx.tune_seed,
                         latency_periods=ctx.latency_periods)
    if ctx.twin is None:  # a real stage and no model to tune on: a safe rule instead
        return rule_pid(ctx.plant, seed=ctx.tune_seed)
    on_model = not ctx.info.simulated  # a real stage, tuned on its model
    common = dict(seed=ctx.tune_seed, settle_n=ctx.settle_n, progress=ctx.progress,
                  derivative=derivative, on_model=on_model, lookahead=config.lookahead,
                  latency_periods=ctx.latency_periods)
    if how.tuner == "iae":
        report = autotune_pid_iae(ctx.twin, ctx.reference, **common)
    else:
        # what the twin does not know, as noise on the members' readings: a model twin's own
        # free-run error; a simulator twin's declared sensor noise (it has no model error)
        noise = ctx.model_residual_um if on_model else (sensor_noise_um(ctx.info) or 0.0)
        spec = EnsembleSpec(gain_margin=how.gain_margin, phase_margin_deg=how.phase_margin_deg)
        report = autotune_pid(ctx.twin, ctx.reference, noise_um=noise, spec=spec, **common)
    if report is None:  # the model twin tracks nothing: fall back to the safe rule
        tuned, tuning = rule_pid(ctx.plant, seed=ctx.tune_seed)
        tuning["method"] = ("rule: the model twin could not be tuned on (no gains tracked 5× "
                            "better than holding still); an integral loop from the stage's "
                            "measured gain instead")
        return tuned, tuning
    return report.config, report.as_dict()


def _pid(ctx: BuildContext) -> Controller:
    how = _pid_tuning(ctx)
    given = dict(ctx.options)
    config = ctx.config(PidConfig(), "pid")
    tuned_here = not set(PID_GAINS) & set(given)
    if not tuned_here:
        tuned, ctx.tuning = config, None
    else:
        tuned, ctx.tuning = _tune_pid(ctx, how, config, derivative=given.get("kd") != 0.0)
        keep = {k: getattr(config, k) for k in ("n", "tracking_periods", "lookahead")
                if k in given}
        tuned = dataclasses.replace(tuned, **keep)
    if how.verifies(ctx.info.simulated, tuned_here):
        before = tuned
        tuned, check = verify_pid(ctx.plant, tuned, ctx.reference[ctx.settle_n:],
                                  seed=ctx.tune_seed, latency_periods=ctx.latency_periods)
        check["tuned"] = {"kp": before.kp, "ki": before.ki, "kd": before.kd}
        ctx.tuning = {**(ctx.tuning or {"method": "given"}), "kp": tuned.kp, "ki": tuned.ki,
                      "kd": tuned.kd, "verified": check}
    return PidController(tuned, ctx.limits, ctx.info.rate_hz,
                         latency_periods=ctx.latency_periods)


def _nmpc(ctx: BuildContext) -> Controller:
    check_narmax(ctx.model, ctx.info, "nmpc")
    config = ctx.config(NmpcConfig(noise_um=sensor_noise_um(ctx.info)), "nmpc")
    return NmpcController(ctx.model, ctx.limits, config, latency_periods=ctx.latency_periods)


def _dlmpc(ctx: BuildContext) -> Controller:
    check_narmax(ctx.model, ctx.info, "dlmpc")
    return DlmpcController(ctx.model, ctx.limits, ctx.config(DlmpcConfig(), "dlmpc"),
                           latency_periods=ctx.latency_periods)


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
