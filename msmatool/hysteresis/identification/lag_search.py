"""lambda* searched by whole fits: one identification (or family fit) per candidate lag.

The candidates and their order are :func:`~msmatool.hysteresis.lagged.search_bandwidth`'s;
here each is scored by the rms output error of what the caller fits through it, and the
search's outcome is put in words.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional

from msmatool.errors import DataError, SolverError
from msmatool.hysteresis.identification.fit_settings import ProgressCallback
from msmatool.hysteresis.identification.prepared_log import checked_log, log_name, median_step
from msmatool.hysteresis.lagged import BandwidthSearch, search_bandwidth
from msmatool.warning_texts import warned


def search_lag(logs, fit, progress: Optional[ProgressCallback]) -> tuple:
    """lambda* searched for these logs: one whole identification per candidate, scored by its
    rms output error over the samples after the warm-ups (pooled, each sample counting once
    whatever ``log_weighting`` says), then one without a lag for what the lag is worth.

    Parameters
    ----------
    logs : sequence of (time, current, displacement)
        Checked first (a time that does not increase is the log's error, not the
        search's); ``fit`` then gets the checked arrays.
    fit : callable
        ``fit(logs, bandwidth_per_s)`` -> (rms error, outcome): the identification at a
        lambda* (1/s; None: without a lag). A candidate whose fit fails (its QP, or its data:
        too few samples, a falling output) scores infinity; when every one fails, the last
        failure is raised.
    progress : callable, optional

    Returns
    -------
    (outcome, BandwidthSearch)
        The best candidate's outcome, and the search.
    """
    checked = [checked_log(*log, name=log_name(index, len(logs)))
               for index, log in enumerate(logs)]
    if all(log.n < 2 for log in checked):
        raise DataError("a lag cannot be searched on logs of one sample")
    logs = [(log.time, log.current, log.displacement) for log in checked]
    best: list = []  # [rms, outcome] of the best candidate so far
    failures: list = []

    def score(bandwidth_per_s: float) -> float:
        try:
            rms, outcome = fit(logs, bandwidth_per_s)
        except (SolverError, DataError) as exc:  # TooFewSamplesError is a DataError
            failures.append(exc)
            return math.inf
        if not best or rms < best[0]:
            best[:] = [rms, outcome]
        return rms

    search = search_bandwidth(score, median_step(checked), progress)
    if not best:
        raise failures[-1]
    # what the lag is worth: the same identification without one
    try:
        static_rms, _ = fit(logs, None)
    except (SolverError, DataError):
        static_rms = None
    if static_rms is not None:
        search = replace(search, rms_error_without_lag=static_rms)
    return best[1], search


def bandwidth_search_warnings(search: BandwidthSearch) -> tuple:
    """What a lag search has to say: that the logs fit better with no lag at all than through
    the best lag found, or else that the best lambda* is at the edge of the searched range."""
    without, chosen = search.rms_error_without_lag, search.chosen_rms_error
    if without is not None and without <= chosen:
        return (warned("lag_none_better", f"the logs fit better without a lag (rms error "
                       f"{without:.4g} against {chosen:.4g} through the best lag found, "
                       f"lambda* = {search.chosen_per_s:.4g} 1/s)"),)
    if not search.at_edge:
        return ()
    edge = ("faster than a third of a sample" if search.chosen_per_s >= max(
        search.bandwidths_per_s) else "slower than a hundred samples")
    return (warned("lag_at_edge", f"the best lag found, lambda* = {search.chosen_per_s:.4g} "
                   f"1/s, is at the edge of the searched range (a lag {edge} may fit better)"),)
