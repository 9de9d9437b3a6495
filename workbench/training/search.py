"""Model selection: a bounded random search over a family's size, lags and regularisation,
each candidate trained on the training split and scored by its free run on the validation
split, within a wall-clock budget; every candidate is reported, the best is kept.

The candidates are drawn without replacement from the family's grid `SPACES` with the search's
seed; the first candidate is always the family's defaults, so a search never ends worse than
`workbench train FAMILY` would. A candidate that fails (diverges, or is refused by the family)
is reported with its reason and skipped. Once the budget is spent no new candidate starts; a
family with a time budget of its own (``ss``) gets the remaining budget shared among the
candidates still to run.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.errors import ConfigError, WorkbenchError
from workbench.training.records import Records

SPACES: dict[str, dict[str, tuple]] = {
    "narmax": {"hidden": (5, 10, 20), "na": (2, 3, 4), "nb": (1, 2, 3)},
    "ss": {"nx": (3, 4, 6), "na": (5, 10, 20), "hidden": (16, 32, 64)},
    "arx": {"na": (1, 2, 3, 4, 6, 8), "nb": (0, 1, 2, 3, 4, 6)},
    "gru": {"hidden": (8, 16, 32), "l2": (0.0, 1e-6, 1e-4)},
    "multistep": {"hidden": (5, 10, 20), "na": (2, 3, 4), "l2": (0.0, 1e-6, 1e-4)},
    "feedforward": {"hidden": (5, 10, 20), "ny": (2, 3, 4), "l2": (0.0, 1e-6, 1e-4)},
}
TIED = {"ss": {"na": "nb"}}  # the encoder reads as many past inputs as outputs


@dataclass(frozen=True)
class SearchConfig:
    candidates: int
    budget_s: float | None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.budget_s is None:
            raise ConfigError("--search needs --search-budget SECONDS: the wall-clock bound on "
                              "the whole search (e.g. --search 8 --search-budget 1800)")
        if not (math.isfinite(self.budget_s) and self.budget_s > 0):
            raise ConfigError(f"--search-budget must be a positive number of seconds, got "
                              f"{self.budget_s}")
        if self.candidates < 1:
            raise ConfigError(f"--search must be ≥ 1 candidates, got {self.candidates}")


def candidates(family: str, given: dict[str, Any], search: SearchConfig) -> list[dict]:
    """Option sets to try: the defaults first, then random grid points. Options the user gave
    are held fixed (they are not searched). Shape: a list of option dicts."""
    if family not in SPACES:
        raise ConfigError(f"train {family} --search: no search space for this family; choose "
                          f"{', '.join(SPACES)}")
    space = {k: v for k, v in SPACES[family].items() if k not in given}
    if not space:
        raise ConfigError(f"train {family} --search: every searched option "
                          f"({', '.join(SPACES[family])}) is fixed on the command line")
    grid = list(itertools.product(*space.values()))
    order = np.random.default_rng(search.seed).permutation(len(grid))
    out = [dict(given)]
    for i in order[:max(search.candidates - 1, 0)]:
        chosen = dict(zip(space, grid[i]))
        for a, b in TIED.get(family, {}).items():
            if a in chosen and b not in given:
                chosen[b] = chosen[a]
        out.append({**given, **chosen})
    return out[:search.candidates]


def free_run_score(model, records: Records) -> float:
    """Free-run RMSE over the records, each scored after the model's lags (or encoder window)
    are filled [output unit]."""
    config = model.config
    span = config.lags().span if hasattr(config, "lags") else config.span
    se, n = 0.0, 0
    for u, y in zip(records.inputs, records.outputs):
        if u.size <= span + 1:
            continue
        e = model.simulate(u, y_init=y)[span:] - y[span:]
        se += float(e @ e) if np.all(np.isfinite(e)) else math.inf
        n += e.size
    if not n:
        raise ConfigError("--search: no validation segment is longer than the lags; the "
                          "dataset needs a val split (datasets create --split …)")
    return math.sqrt(se / n)


def run_search(family: str, given: dict, search: SearchConfig, train_one, val: Records):
    """Train every candidate with ``train_one(options, budget_s) -> (model, report)`` while the
    budget lasts. Returns the best model, its report and the table of all candidates."""
    started = time.perf_counter()
    pool = candidates(family, given, search)
    table, best = [], None
    for i, options in enumerate(pool):
        left = search.budget_s - (time.perf_counter() - started)
        if left <= 0:
            table.append({"options": options, "status": "not run (budget spent)"})
            continue
        t0 = time.perf_counter()
        try:
            model, report = train_one(options, left / (len(pool) - i))
            score = free_run_score(model, val)
            status = "ok" if math.isfinite(score) else "diverged"
        except WorkbenchError as exc:
            table.append({"options": options, "status": f"failed: {exc}"})
            continue
        table.append({"options": options, "status": status, "val_free_run_rmse": score,
                      "seconds": time.perf_counter() - t0})
        if status == "ok" and (best is None or score < best[2]):
            best = (model, report, score, i)
    if best is None:
        raise ConfigError(f"train {family} --search: no candidate produced a model within "
                          f"{search.budget_s:g} s; raise --search-budget")
    model, report, score, index = best
    return model, {**report, "search": {"candidates": table, "best": index,
                                        "best_val_free_run_rmse": score,
                                        "budget_s": search.budget_s,
                                        "seconds": time.perf_counter() - started}}
