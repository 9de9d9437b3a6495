"""An identified model as a plant: the digital twin that replay and tuning can run against.

``--plant model:models/NAME`` steps the model's free run: each command u(k) yields the model's
y(k) from its own past outputs, as `NarmaxModel.simulate` would, one sample at a time (the
same runtime as the NMPC predictor, `workbench.models.narmax_runtime`). The command range comes from the model's training data,
so a twin is never driven where its model was never identified.
"""

from __future__ import annotations

import numpy as np

from workbench.errors import ConfigError
from workbench.models.delay import model_latency
from workbench.models.narmax_runtime import NarmaxState, predict, workspace
from workbench.plants.protocol import PlantBase, PlantInfo, Sample, block_from_samples, \
    check_command, check_commands



class ModelPlant(PlantBase):
    """A NARMAX model stepped as a `Plant` (kind ``model``, simulated, no state channels).

    Parameters
    ----------
    model : NarmaxModel
        The identified model.
    name : str
        The plant's name in logs (``model:models/NAME`` or ``model twin of …``).
    rest : (float, float)
        (command [V], displacement [um]) at rest — a replayed log's first sample.
    command_range : (float, float), optional
        [V]; default: the range the model was trained on.
    """

    def __init__(self, model, *, name: str, rest: tuple[float, float],
                 command_range: tuple[float, float] | None = None):
        self.state = NarmaxState(model)
        ranges = model.artifact["dataset"].get("ranges", {}) if hasattr(model, "artifact") else {}
        lo, hi = command_range or ranges.get("command") or (-np.inf, np.inf)
        if not np.isfinite(lo) or not np.isfinite(hi):
            raise ConfigError(f"{name}: the model records no command range; retrain it with "
                              "this version (artifacts now keep their training ranges)")
        self.info = PlantInfo(kind="model", name=name, rate_hz=float(model.rate_hz),
                              command_min_v=float(lo), command_max_v=float(hi),
                              rest_v=float(rest[0]), simulated=True,
                              parameters={"model": name, "family": model.family},
                              latency_s=(model_latency(model) or {}).get("s"))
        st = self.state
        self._work = workspace(st.na, st.ca.size, st.D, 1, 1, st.upast.size)
        self._U, self._y = np.zeros(1), np.zeros(1)
        self._d1, self._d2 = np.empty((1, 1)), np.empty((1, 1, 1))
        self._rest_y = float(rest[1])

    def reset(self, seed: int | None = None) -> Sample:
        """Settled at the rest state (the model is deterministic: ``seed`` is unused)."""
        self.state.reset(self._rest_y, self.info.rest_v)
        self.y, self.k = self._rest_y, 0
        return Sample(0, self.info.rest_v, self.y, {})

    def _advance(self, u: float) -> float:
        st = self.state
        self._U[0] = u - st.upast[0]
        predict(*st.args(), st.hist, st.z, st.upast, self._U, 1, 0, self._y, self._d1,
                self._d2, self._work)
        self.y = float(st.denormalise(self._y[0]))
        st.commanded(u)
        st.measured(self.y)
        return self.y

    def step(self, command_v: float) -> Sample:
        """One control period of the model's free run.

        Parameters
        ----------
        command_v : float
            The command, V; clipped to the command range.

        Returns
        -------
        Sample
            At ``t_ns`` = k·period (ns): the command applied (V) and the model's
            displacement (µm); no state channels.
        """
        u = min(self.info.command_max_v, max(self.info.command_min_v, check_command(command_v)))
        y = self._advance(u)
        self.k += 1
        return Sample(self.k * self.info.period_ns, u, y, {})

    def simulate(self, commands_v: np.ndarray):
        """`step` over every command.

        Parameters
        ----------
        commands_v : ndarray, shape (n,)
            Commands, V.

        Returns
        -------
        Block
            ``t_ns`` (int64, ns), ``command`` (V) and ``displacement`` (µm), each (n,).
        """
        return block_from_samples([self.step(float(u)) for u in check_commands(commands_v)],
                                  self.info)
