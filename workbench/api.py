"""The public Python API: the command line's stages as functions (docs/api.md).

Each function takes plain values (paths, numbers, a dict of options), builds the same request
its ``workbench`` verb builds and calls the same stage function — there is no second
implementation. Each returns what the stage returns (a summary dataclass with ``as_dict()``,
or a dict), and raises the `workbench.errors.WorkbenchError` subclass, with the same one-line
message, that the verb would print.

Relative paths are taken from the workspace, as on the command line: ``workspace=DIR`` if
given, else ``$WORKBENCH_HOME``, else the current directory (`workbench.workspace`).

Imports are lazy: this module needs only the standard library until a function runs, and
`load_model` of a NARMAX never imports torch (training does).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from workbench.errors import ConfigError, WorkbenchError
from workbench.workspace import Workspace

__all__ = ["acquire", "read_log", "create_dataset", "open_dataset", "train", "load_model",
           "evaluate", "trial", "replay", "compare", "Workspace", "WorkbenchError"]

PathLike = str | os.PathLike


def _ws(workspace: PathLike | Workspace | None) -> Workspace:
    return workspace if isinstance(workspace, Workspace) else Workspace.resolve(workspace)


def _seed(seed: int | None) -> int:
    """A seed as the CLI takes it: random (and recorded in the log) when omitted."""
    if seed is None:
        return secrets.randbelow(2**31)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ConfigError(f"seed must be an integer in 0…2^63−1, got {seed!r}")
    return seed


def acquire(out: PathLike, *, plant: str = "p753", excitation: str = "multisine",
            duration_s: float = 10.0, rate_hz: float | None = None, seed: int | None = None,
            plant_args: Mapping[str, Any] | None = None, settle_s: float = 1.0,
            realtime: bool = False, device_paced: bool = False, force: bool = False,
            workspace: PathLike | Workspace | None = None,
            on_block: Callable | None = None, **shape: Any):
    """Excite a plant and log the session: ``workbench acquire``.

    Parameters
    ----------
    out : path
        The session log to write (``.mcap``); relative to the workspace.
    plant : str
        A preset (``p753``, ``pk4fyc2``, ``selfsensing250``, ``passd``), ``py:MODULE:CLASS``
        or ``gcs:PORT``.
    excitation : str
        ``sine``, ``multisine``, ``chirp``, ``triangle``, ``sawtooth``, ``step``,
        ``staircase``, ``aprbs`` or ``mixed-sines``.
    duration_s : float
        Seconds of excitation [s].
    rate_hz : float, optional
        Control rate [Hz]; the plant's own when omitted.
    seed : int, optional
        Seeds the excitation and the simulator's noise; random (and recorded) when omitted.
    plant_args : mapping, optional
        Preset overrides or plugin constructor arguments, e.g. ``{"payload_g": 260}``.
    settle_s : float
        Ramp to the first command and hold it this long before the excitation [s].
    realtime, device_paced, force : bool
        As ``--realtime``, ``--device-paced``, ``--force``.
    workspace : path or Workspace, optional
        Where relative paths live.
    on_block : callable, optional
        ``on_block(block, done, total)`` for every logged block of samples.
    **shape
        The excitation's own fields: ``amplitude``, ``offset``, ``rms`` [V], ``frequency_hz``,
        ``phase_deg``, ``band_hz=(lo, hi)``, ``periods``, ``delay_s``, …

    Returns
    -------
    workbench.acquisition.AcquisitionSummary
        Path, samples, ranges, timing; ``as_dict()`` is the CLI's ``--json``.
    """
    from workbench.acquisition import AcquisitionConfig
    from workbench.acquisition import acquire as stage
    from workbench.excitation import make_excitation

    config = AcquisitionConfig(
        plant=plant, plant_args=dict(plant_args or {}), rate_hz=rate_hz,
        excitation=make_excitation(excitation, **shape), duration_s=duration_s,
        seed=_seed(seed), out=_ws(workspace).output(out), realtime=realtime, force=force,
        settle_s=settle_s, device_paced=device_paced)
    return stage(config, on_block=on_block)


def read_log(path: PathLike, *, topics: set[str] | None = None,
             workspace: PathLike | Workspace | None = None):
    """Read a session log (any kind: acquisition, import, trial, replay, rig).

    Parameters
    ----------
    path : path
        The ``.mcap`` file; relative to the workspace (then the current directory).
    topics : set of str, optional
        Block topics to decode (default: all).

    Returns
    -------
    workbench.logs.SessionLog
        ``.session`` (metadata), ``.status``, ``.frame()`` (a polars DataFrame of the samples,
        columns in the units of ``.units()``).
    """
    from workbench.logs import read_log as stage

    return stage(_ws(workspace).input(path), topics=topics)


def create_dataset(name: str, sources: Iterable[PathLike], *,
                   split: tuple[float, float, float] = (0.7, 0.15, 0.15),
                   split_by: str = "segment", resample_hz: float | None = None,
                   segments: Iterable[tuple[float, float | None]] = (),
                   columns: Iterable[str] | None = None, allow_truncated: bool = False,
                   workspace: PathLike | Workspace | None = None):
    """Build (or find) a dataset version from session logs: ``workbench datasets create``.

    Parameters
    ----------
    name : str
        The dataset's name; the version is ``NAME@vN``.
    sources : iterable of path
        Session logs.
    split : (train, val, test)
        Contiguous fractions, summing to 1.
    split_by : str
        ``segment`` (each segment split in time) or ``log`` (whole logs per split).
    resample_hz : float, optional
        Resample every source to this rate [Hz].
    segments : iterable of (start_s, end_s or None)
        Keep only these seconds of each log [s].
    columns : iterable of str, optional
        Default: every column all sources share.
    allow_truncated : bool
        Use what a log cut short by a crash recovered.

    Returns
    -------
    workbench.datasets.BuildResult
        ``.ref.id`` (``NAME@vN``), ``.created`` (False: identical inputs, existing version),
        ``.manifest``.
    """
    from workbench.datasets import BuildConfig, create

    config = BuildConfig(name=name, sources=tuple(str(s) for s in sources),
                         split=tuple(split), split_by=split_by, resample_hz=resample_hz,
                         segments=tuple(segments),
                         columns=tuple(columns) if columns is not None else None,
                         allow_truncated=allow_truncated)
    return create(config, _ws(workspace))


def open_dataset(ref: str, *, workspace: PathLike | Workspace | None = None):
    """Open a dataset version by name (``NAME``: the latest, or ``NAME@vN``), checked against
    its manifest: ``workbench datasets show``.

    Returns
    -------
    workbench.datasets.DatasetVersion
        ``.id``, ``.rate_hz``, ``.columns``; ``.split("train"|"val"|"test")`` gives a split,
        whose ``.segments([column, …])`` are dicts of (n,) arrays and ``.frame()`` one polars
        DataFrame.
    """
    from workbench.datasets import DatasetVersion

    return DatasetVersion.open(ref, _ws(workspace))


def train(family: str, dataset: str, out: PathLike, *, seed: int = 0, force: bool = False,
          workspace: PathLike | Workspace | None = None,
          progress: Callable[[str, int, float, float], None] | None = None,
          **options: Any) -> dict:
    """Identify a model family on a dataset version: ``workbench train``.

    Parameters
    ----------
    family : str
        ``narmax``, ``arx``, ``ss``, ``gru``, ``multistep``, ``cascade``, ``inverse`` or
        ``feedforward``.
    dataset : str
        ``NAME`` (latest version) or ``NAME@vN``.
    out : path
        The model folder to write (``models/NAME``).
    seed : int
        Initial weights' seed.
    progress : callable, optional
        ``progress(stage, iteration, train_rmse, validation)`` each iteration.
    **options
        The verb's options with underscores: ``na``, ``nb``, ``nk``, ``hidden``, ``form``,
        ``creep_taus_s`` (a tuple of s; ``()`` for none), ``windows`` (samples),
        ``max_iter``, ``patience``, ``lr``, ``l2``, ``batch``, ``algorithm``, ``loss``, …

    Returns
    -------
    dict
        ``out``, ``family``, ``dataset`` and the training ``report`` (the CLI's ``--json``).
    """
    from workbench.training.run import TrainConfig  # torch only for the families it trains
    from workbench.training.run import train as stage

    config = TrainConfig(family, dataset, Path(out), dict(options), seed, force)
    return stage(config, _ws(workspace), progress=progress)


def load_model(folder: PathLike, *, workspace: PathLike | Workspace | None = None):
    """Load a model artifact (``models/NAME``) after checking every file, hash and shape.

    Returns
    -------
    model
        `workbench.models.narmax.NarmaxModel` (``simulate(u, y_init=…)``,
        ``predict(u, y)``), ``ArxModel``, ``GruModel``, … — numpy runtimes; a NARMAX or ARX
        loads without torch.
    """
    from workbench.models.artifacts import load

    return load(_ws(workspace).input(folder))


def evaluate(model: PathLike, *, logs: Iterable[PathLike] | None = None,
             dataset: str | None = None, split: str = "test", analysis: bool = False,
             workspace: PathLike | Workspace | None = None) -> dict[str, Any]:
    """One-step and free-run errors of a model on session logs or a dataset split:
    ``workbench evaluate``.

    Parameters
    ----------
    model : path
        A model folder (``models/NAME``).
    logs : iterable of path, optional
        Session logs, one record each (scored on their excitation phase); or
    dataset : str, optional
        A dataset version (``NAME`` or ``NAME@vN``), evaluated on its ``split``.
    split : str
        ``train``, ``val`` or ``test``.
    analysis : bool
        Add the system-identification analysis (NRMS, residual correlations, BLA, …;
        docs/analysis.md) under ``"analysis"``.

    Returns
    -------
    dict
        ``free_run`` and ``one_step`` (``rmse``, ``max``, ``nrmse``, ``fit_percent``, in the
        output's ``unit``) over all records, and ``records``: the same per record — what
        ``workbench evaluate --json`` prints.
    """
    from workbench.datasets import DatasetVersion
    from workbench.evaluation import evaluate_folder

    if split not in ("train", "val", "test"):
        raise ConfigError(f"split is train, val or test; got {split!r}")
    ws = _ws(workspace)
    return evaluate_folder(ws.input(model),
                           logs=[ws.input(p) for p in logs] if logs is not None else None,
                           dataset=DatasetVersion.open(dataset, ws) if dataset else None,
                           split=split, analysis=analysis)


def _reference(kind: str, amplitude_um, offset_um, target_um, shape: dict):
    """The `ReferenceSpec` ``trial`` tracks: a shape in um (the excitation's fields)."""
    from workbench.excitation import make_excitation
    from workbench.references import KINDS, ReferenceSpec

    params = dict(shape)
    if amplitude_um is not None:
        params["amplitude"] = amplitude_um  # the shape's field, in the reference's unit (um)
    if offset_um is not None:
        params["offset"] = offset_um
    if kind.startswith("file:") or kind not in KINDS:  # parse refuses, or takes, it by name
        return ReferenceSpec.parse(kind, params, target_um)
    # as `workbench trial` records it: every field of the shape that has a value
    filled = {k: v for k, v in vars(make_excitation(kind, **params)).items() if v is not None}
    return ReferenceSpec.parse(kind, filled, target_um)


def trial(out: PathLike, *, controller: str, plant: str = "p753",
          model: PathLike | None = None, reference: str = "sine",
          amplitude_um: float | None = None, offset_um: float | None = None,
          target_um: float | None = None, duration_s: float = 2.0, settle_s: float = 0.2,
          rate_hz: float | None = None, seed: int | None = None,
          plant_args: Mapping[str, Any] | None = None,
          options: Mapping[str, Any] | None = None, divergence_um: float | None = None,
          backend: str = "numba", realtime: bool = False, force: bool = False,
          workspace: PathLike | Workspace | None = None,
          on_progress: Callable[[int, int], None] | None = None, **shape: Any):
    """Run a controller in closed loop and log the trial: ``workbench trial``.

    Parameters
    ----------
    out : path
        The trial log to write.
    controller : str
        ``pid``, ``nmpc``, ``dlmpc``, ``feedforward``, ``iftsmc``, ``nmpc-multistep``,
        ``passd``.
    plant : str
        As in `acquire`.
    model : path, optional
        The identified model the controller predicts with (``models/NAME``).
    reference : str
        A shape (``sine``, ``triangle``, ``step``, …) or ``file:PATH.csv``.
    amplitude_um, offset_um : float, optional
        Peak deviation and offset of the shape [um]; without them a shape fills the model's
        training range.
    target_um : float, optional
        A step's final position [um].
    duration_s, settle_s : float
        Seconds of tracking, and of settling before it [s].
    options : mapping, optional
        The controller's ``--set`` options, e.g. ``{"kp": 0.5, "ki": 2000, "kd": 0}``.
    **shape
        The shape's other fields: ``frequency_hz``, ``phase_deg``, ``band_hz``, ``levels``,
        ``delay_s``, ``components``.

    Returns
    -------
    workbench.trials.TrialSummary
        ``.status`` (``completed``, ``diverged``, …), ``.metrics`` (MAE, RMSE, MAX [um], IAE
        [um·s], RRMSE [%]), ``.path``; a diverged trial is returned, not raised (the CLI exits 3).
    """
    from workbench.composition.plants import PlantSpec
    from workbench.composition.request import TrialRequest
    from workbench.trials import run_trial

    ws = _ws(workspace)
    request = TrialRequest(
        plant=PlantSpec(plant, dict(plant_args or {}), rate_hz), controller=controller,
        out=ws.output(out), reference=_reference(reference, amplitude_um, offset_um,
                                                 target_um, shape),
        duration_s=duration_s, model=ws.input(model) if model else None,
        options=_model_paths(options, ws), settle_s=settle_s, seed=_seed(seed),
        realtime=realtime, force=force, divergence_um=divergence_um, backend=backend)
    return run_trial(request, resolve=ws.input, on_progress=on_progress)


def _model_paths(options: Mapping[str, Any] | None, ws: Workspace) -> dict:
    """Controller options with the model folders they name resolved in the workspace."""
    from workbench.control.base import MODEL_OPTIONS

    return {k: str(ws.input(v)) if k in MODEL_OPTIONS and isinstance(v, (str, os.PathLike))
            and v else v for k, v in dict(options or {}).items()}


def replay(log: PathLike, out: PathLike, *, controller: str, model: PathLike | None = None,
           plant: str | None = None, plant_args: Mapping[str, Any] | None = None,
           options: Mapping[str, Any] | None = None, force: bool = False,
           workspace: PathLike | Workspace | None = None,
           on_progress: Callable[[int, int], None] | None = None):
    """Re-run a trial log's reference through another controller: ``workbench replay``.

    Parameters
    ----------
    log : path
        A trial log.
    out : path
        The replay's log.
    controller, model, options
        As in `trial`.
    plant : str, optional
        Default: the logged plant with its arguments and seed; ``model:models/NAME`` replays
        against an identified model as digital twin.

    Returns
    -------
    workbench.trials.TrialSummary
    """
    from workbench.replaying import run_replay

    ws = _ws(workspace)
    return run_replay(ws.input(log), controller=controller, out=ws.output(out), plant=plant,
                      plant_args=dict(plant_args) if plant_args is not None else None,
                      model=ws.input(model) if model else None,
                      options=_model_paths(options, ws), force=force, resolve=ws.input,
                      on_progress=on_progress)


def compare(controllers: Iterable[str], references: Iterable[str], *, plant: str = "p753",
            model: PathLike | None = None, amplitude_um: float = 4.0, offset_um: float = 4.0,
            duration_s: float = 1.0, settle_s: float = 0.2, rate_hz: float | None = None,
            seed: int | None = None, plant_args: Mapping[str, Any] | None = None,
            options: Mapping[str, Mapping[str, Any]] | None = None,
            out_dir: PathLike = "runs/compare", force: bool = False,
            workspace: PathLike | Workspace | None = None) -> list[dict]:
    """Controllers side by side on the same references (`001_…` Table IV): ``workbench compare``.

    Parameters
    ----------
    controllers : iterable of str
        E.g. ``["pid", "nmpc"]``; the first is the baseline of the ratios.
    references : iterable of str
        ``KIND:F1,F2,…`` items, e.g. ``["sine:1,10,50"]`` [Hz].
    options : mapping, optional
        Per controller, e.g. ``{"nmpc": {"rho": 0.1, "model": "models/other"}}``.
    amplitude_um, offset_um, duration_s, settle_s
        Every reference's amplitude and offset [um], tracking and settling time [s].

    Returns
    -------
    list of dict
        One row per reference: ``reference``, ``frequency_hz`` and per controller its metrics,
        ``status`` and ``log`` (the CLI's ``--json`` ``rows``).
    """
    from workbench.composition.plants import PlantSpec
    from workbench.comparing import CompareRequest, parse_references, run_compare

    ws = _ws(workspace)
    names = [c.strip() for c in controllers if c.strip()]
    if not names or len(set(names)) < len(names):
        raise ConfigError(f"controllers {names!r}: name each controller once, e.g. pid,nmpc")
    per = {c: dict((options or {}).get(c, {})) for c in names}
    unknown = sorted(set(options or {}) - set(names))
    if unknown:
        raise ConfigError(f"options for {', '.join(unknown)}: not among the controllers "
                          f"{', '.join(names)}")
    models = {c: per[c].pop("model", model) for c in names}
    request = CompareRequest(
        plant=PlantSpec(plant, dict(plant_args or {}), rate_hz), controllers=tuple(names),
        rows=tuple(parse_references(list(references))), out_dir=ws.output(out_dir),
        models={c: ws.input(m) if m else None for c, m in models.items()},
        options={c: _model_paths(o, ws) for c, o in per.items()}, amplitude_um=amplitude_um,
        offset_um=offset_um, duration_s=duration_s, settle_s=settle_s, force=force,
        seed=_seed(seed))
    return run_compare(request, resolve=ws.input)
