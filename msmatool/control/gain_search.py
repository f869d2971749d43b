"""The seeded search of the controller's gains on the simulated actuator (``tune``).

The cost of a set of gains (alpha, k, beta, gamma, gamma_b) is, summed over the scenarios,

    rms tracking error (um)
    + saturation_weight_um * fraction of the steps in saturation
    + variation_weight_um_s_per_a * total variation of the current per second (A/s)

The search is seeded and deterministic: the default gains, then ``budget - 1`` candidates from a
scrambled Sobol sequence (scipy.stats.qmc) over the logarithms of the gain bounds, each gain
clipped to its constraints (alpha dt <= 0.1). Candidates are independent, so they run wherever
the caller's executor puts them (a local process pool, a Dask cluster); results are collected in
candidate order and the best is the first of the lowest cost, whatever the executor and the
number of workers. The default gains are candidate 0, so the tuned cost is never
worse than theirs.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, replace
from typing import Callable, Optional, Sequence

import numpy as np

from msmatool.control.controller import ControllerGains
from msmatool.control.scenarios import Scenario
from msmatool.control.simulation import TEMPERATURE_NOISE_RMS_C, DivergenceError, simulate
from msmatool.errors import ConfigError, MsmaError

TUNED_GAINS = ("alpha_per_s", "k_per_s", "beta_per_s", "gamma", "gamma_b")


#: bounds of the search's size (a budget is candidates, each a few simulations)
MAX_BUDGET = 100_000
MAX_JOBS = 256


@dataclass(frozen=True)
class TuneSettings:
    """The search (units in the names).

    Attributes
    ----------
    budget : int
        Candidates evaluated, the default gains included (>= 1).
    seed : int
        Seed of the Sobol scrambling and of the sensor noise.
    jobs : int
        Worker processes (>= 1).
    saturation_weight_um : float
        Cost of spending the whole run in saturation, um.
    variation_weight_um_s_per_a : float
        Cost per A/s of current total variation, um s/A.
    bounds : dict gain -> (low, high)
        Search interval of each tuned gain (low > 0).
    """

    budget: int = 24
    seed: int = 0
    jobs: int = 1
    saturation_weight_um: float = 10.0
    variation_weight_um_s_per_a: float = 0.05
    bounds: dict = None

    def __post_init__(self):
        for name in ("budget", "seed", "jobs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"tune {name} must be an integer, got {value!r}")
        if not 1 <= self.budget <= MAX_BUDGET:
            raise ConfigError(f"the tune budget must be in 1 .. {MAX_BUDGET}, got {self.budget}")
        if self.seed < 0:
            raise ConfigError(f"the tune seed must be >= 0, got {self.seed}")
        if not 1 <= self.jobs <= MAX_JOBS:
            raise ConfigError(f"tune jobs must be in 1 .. {MAX_JOBS}, got {self.jobs}")
        for name in ("saturation_weight_um", "variation_weight_um_s_per_a"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"tune {name} must be >= 0, got {getattr(self, name)}")
        bounds = dict(DEFAULT_BOUNDS if self.bounds is None else self.bounds)
        for name, interval in bounds.items():
            if name not in TUNED_GAINS:
                raise ConfigError(f"tune bounds: unknown gain '{name}' (tuned: {', '.join(TUNED_GAINS)})")
            if (not isinstance(interval, (list, tuple)) or len(interval) != 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               and math.isfinite(v) for v in interval)
                    or not 0 < interval[0] <= interval[1]):
                raise ConfigError(f"tune bounds for {name} must be [low, high], finite, with "
                                  f"0 < low <= high, got {interval!r}")
        object.__setattr__(self, "bounds", {k: tuple(map(float, bounds[k])) for k in TUNED_GAINS
                                            if k in bounds})

    def to_dict(self) -> dict:
        out = asdict(self)
        out["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        return out


DEFAULT_BOUNDS = {
    "alpha_per_s": (20.0, 200.0),
    "k_per_s": (1.0, 100.0),
    "beta_per_s": (0.1, 10.0),
    "gamma": (1e-6, 1e-2),
    "gamma_b": (0.01, 5.0),
}


@dataclass(frozen=True)
class TuneResult:
    """The best gains found, their cost, the default gains' cost, and every candidate."""

    gains: ControllerGains
    cost: float
    default_cost: float
    candidates: tuple  # of (gains dict, cost, per-scenario metrics)

    def to_dict(self) -> dict:
        return {"cost": self.cost, "default_cost": self.default_cost,
                "gains": {name: getattr(self.gains, name) for name in TUNED_GAINS}}


def candidate_gains(base: ControllerGains, settings: TuneSettings) -> list:
    """The default gains, then budget - 1 Sobol points over the log-bounds (deterministic)."""
    from scipy.stats import qmc

    names = list(settings.bounds)
    candidates = [base]
    if settings.budget > 1 and names:
        sampler = qmc.Sobol(d=len(names), scramble=True, seed=settings.seed)
        with warnings.catch_warnings():  # a budget need not be a power of two
            warnings.filterwarnings("ignore", message=".*balance properties.*")
            points = sampler.random(settings.budget - 1)
        for point in points:
            values = {}
            for name, u in zip(names, point):
                low, high = settings.bounds[name]
                values[name] = math.exp(math.log(low) + u * (math.log(high) - math.log(low)))
            values["alpha_per_s"] = min(values.get("alpha_per_s", base.alpha_per_s),
                                        0.1 / base.dt_s)
            candidates.append(replace(base, **values))
    return candidates


def evaluate(job) -> tuple:
    """Cost of one candidate: (cost, metrics per scenario). Runs in a worker process."""
    model, gains, scenarios, plant, settings, lambda0, temperature_noise_rms_c = job
    total = 0.0
    metrics = []
    for scenario in scenarios:
        try:
            run = simulate(model, gains, scenario, plant, seed=settings.seed,
                           lambda_initial_per_s=lambda0,
                           temperature_noise_rms_c=temperature_noise_rms_c)
        except DivergenceError:
            return math.inf, None
        current = run.columns["input"]
        variation_per_s = float(np.sum(np.abs(np.diff(current)))) / scenario.duration_s
        m = dict(run.metrics)
        m["current_variation_a_per_s"] = variation_per_s
        metrics.append(m)
        total += (m["rms_tracking_error"]
                  + settings.saturation_weight_um * m["saturation_fraction"]
                  + settings.variation_weight_um_s_per_a * variation_per_s)
    return total, metrics


def tune(model, base: ControllerGains, scenarios: Sequence[Scenario],
         plant, settings: TuneSettings,
         progress: Optional[Callable[[str, int, int], None]] = None,
         lambda_initial_per_s: Optional[float] = None, executor=None,
         temperature_noise_rms_c: float = TEMPERATURE_NOISE_RMS_C) -> TuneResult:
    """Search the gains that minimise the cost; see the module docstring.

    ``model`` is an MPIM or a temperature family (whose controller reads the scenario's
    temperature plus white noise of ``temperature_noise_rms_c``, °C rms).
    ``lambda_initial_per_s`` (the model file's identified lambda*) starts every candidate's
    lambda_hat. ``executor`` (a :class:`msmatool.workflows.executors.Executor`) runs the
    candidates; None runs them one after another in this process.
    """
    report = progress or (lambda stage, done, total: None)
    if not scenarios:
        raise ConfigError("tune needs at least one scenario")
    candidates = candidate_gains(base, settings)
    jobs = [(model, gains, tuple(scenarios), plant, settings, lambda_initial_per_s,
             temperature_noise_rms_c) for gains in candidates]
    report("candidate gains", 0, len(jobs))
    if executor is None:
        results = []
        for index, job in enumerate(jobs, start=1):
            results.append(evaluate(job))
            report("candidate gains", index, len(jobs))
    else:
        done = 0

        def arrived(index, outcome):
            nonlocal done
            done += 1
            report("candidate gains", done, len(jobs))

        results = executor.run(evaluate, jobs, len(jobs), arrived)
        for index, outcome in enumerate(results):
            if not isinstance(outcome, tuple):  # a TaskFailure: the worker raised
                raise MsmaError(f"tune: candidate {index} failed on its worker "
                                  f"({outcome.message})")
    costs = [cost for cost, _ in results]
    if not math.isfinite(costs[0]):
        raise ConfigError("the default gains diverge on these scenarios: fix them before tuning")
    best = min(range(len(costs)), key=lambda index: (costs[index], index))
    return TuneResult(
        gains=candidates[best],
        cost=costs[best],
        default_cost=costs[0],
        candidates=tuple((asdict(g), c, m) for g, (c, m) in zip(candidates, results)),
    )
