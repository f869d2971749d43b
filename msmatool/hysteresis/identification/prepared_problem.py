"""One identification's data, prepared: the logs normalized, start thresholds, warm-ups, rows.

Every stage runs on a :class:`PreparedProblem` (:mod:`~.qp_weights`, :mod:`~.refinement`,
:mod:`~.log_offsets`, :mod:`~.fitted_result`; the temperature family's refinement,
:mod:`msmatool.hysteresis.family_fit`, reads it too). All work is done in normalized units
(centred input / max|i - i_0|, output relative to sigma_0 / max|x - sigma_0|), which keeps the
QP and the refinement well conditioned whatever the units.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from msmatool.errors import ConfigError, DataError, TooFewSamplesError
from msmatool.hysteresis.evaluate import resolve_warmup
from msmatool.hysteresis.identification.fit_settings import IdentificationSettings
from msmatool.hysteresis.identification.prepared_log import checked_log, log_name, median_step
from msmatool.hysteresis.identification.qp_weights import (
    QP_RECENTRING_PASSES, model_qp, threshold_search_qp,
)
from msmatool.hysteresis.lagged import noise_gain
from msmatool.hysteresis.operators import SampledSignal, forgetting_sample
from msmatool.hysteresis.output_error import Loss, SlopeLayout, slope_objective
from msmatool.hysteresis.thresholds import (
    adapted_thresholds, quantile_deadzone_thresholds, quantile_play_thresholds,
    uniform_deadzone_thresholds, uniform_play_thresholds,
)
from msmatool.warning_texts import warned

#: samples each of several logs must keep after its warm-up (its metrics need a range)
_LEAST_SAMPLES_PER_LOG = 10
_MULTISTART_MAX_ROWS = 5_000
#: fewer fitted samples per parameter than this get a warning
_SAMPLES_PER_PARAMETER = 10
#: a lag whose inversion amplifies white sensor noise more than this gets a warning (a time
#: constant of about 14 samples)
_LAG_NOISE_GAIN_WARNED = 20.0


class FitRows(NamedTuple):
    """The rows an objective runs on (normalized units): the plays at them, the target and
    each row's weight's square root (None: all 1)."""

    plays: np.ndarray
    target: np.ndarray
    row_scale: Optional[np.ndarray]

    def objective(self, slopes: SlopeLayout, loss: Loss):
        """The output-error objective over the slopes on these rows."""
        return slope_objective(slopes, self.plays, self.target, loss, self.row_scale)

    def weighted_residuals(self, slopes: SlopeLayout, theta) -> np.ndarray:
        """The weighted residuals of the slopes ``theta`` on these rows."""
        residuals, _ = slopes.residuals(self.plays, self.target, theta, want_jacobian=False)
        return residuals if self.row_scale is None else residuals * self.row_scale


class PreparedProblem:
    """One identification's data, prepared: the checks of the logs, the normalization, the
    start thresholds, the warm-ups and the rows fitted.

    Several logs are fitted as one: one normalization over all of them, each with its own
    warm-up and its plays from the zero state at its start (they never run across the gap
    between two logs), their fitted rows one after the other. Everything is in normalized
    units (see the module docstring); ``warnings`` collects what the result reports.
    """

    def __init__(self, logs, settings: IdentificationSettings, report, warm_starts=(),
                 polish: bool = True):
        self.settings = settings
        self.report = report
        self.polish = polish
        self.method = settings.threshold_method
        self.warnings = []
        self.logs = [checked_log(*log, name=log_name(index, len(logs)))
                     for index, log in enumerate(logs)]
        if not self.logs:
            raise DataError("no log to identify from")
        if settings.bandwidth_per_s is not None:
            for log in self.logs:
                log.fit_to_quasi_static(settings.bandwidth_per_s)
        self._normalize_input()
        # stage 1: the start thresholds; optimize starts from the better of two placements
        placements = ("uniform", "quantile") if self.method == "optimize" else (self.method,)
        play_starts = self._play_starts(placements)
        self._choose_warmup(play_starts)
        self._normalize_output()
        self.starts = self._starts(play_starts, self._deadzone_starts(placements), warm_starts)
        self._choose_rows()
        self._check_sensor_signs()
        self._choose_solvers()

    def _normalize_input(self):
        """The input offset i_0 and scale max|i - i_0| over every log, and each log's
        normalized input; refuses an offset outside the input's range and a constant input."""
        settings = self.settings
        current_min = min(log.current_min for log in self.logs)
        current_max = max(log.current_max for log in self.logs)
        input_offset = (0.5 * (current_max + current_min) if settings.input_offset is None
                        else settings.input_offset)
        if not current_min <= input_offset <= current_max:
            raise ConfigError(
                f"the input offset {input_offset:g} lies outside the input's range "
                f"[{current_min:g}, {current_max:g}]"
            )
        # max|i - i_0| is reached at an extreme of i (rounding is monotone and symmetric)
        input_scale = float(max(current_max - input_offset, input_offset - current_min))
        if current_max == current_min or input_scale == 0.0:
            raise DataError("the input is constant: there is no hysteresis to identify")
        self.input_offset, self.input_scale = input_offset, input_scale
        for log in self.logs:
            log.normalized_input = (log.current - input_offset) / input_scale

    def _play_starts(self, placements) -> list:
        """The start play thresholds (normalized): the user's, or one per placement."""
        settings = self.settings
        if settings.play_thresholds is not None:
            return [np.array(settings.play_thresholds) / self.input_scale]
        pooled_input = (self.logs[0].normalized_input if len(self.logs) == 1
                        else np.concatenate([log.normalized_input for log in self.logs]))
        return [
            uniform_play_thresholds(settings.play_order, 1.0) if placement == "uniform"
            else quantile_play_thresholds(settings.play_order, pooled_input)
            for placement in placements
        ]

    def _normalize_output(self):
        """The output centre and scale over every log's samples after its warm-up, and each
        log's normalized output (under per-log offsets, each log first brought to the level
        of the others); refuses an output that is constant there."""
        measured = [log.displacement[log.warmup:] for log in self.logs]
        if len(self.logs) > 1:
            for log, values in zip(self.logs, measured):
                if np.ptp(values) == 0.0:
                    raise DataError(f"{log.name}: the output is constant after the warm-up: "
                                    "there is nothing to fit")
        # per-log offsets: each log's output is first brought to the level of the others (its
        # median to their mean: a glitch does not move it), so that the normalization, the
        # breakpoints and the QP do not spread over the gap between the runs; the refinement
        # then fits the offsets exactly (polish_offsets)
        middles = (np.array([float(np.median(values)) for values in measured])
                   if self.per_log_offsets else np.zeros(len(self.logs)))
        self.aligned = (middles - middles.mean() if self.per_log_offsets
                        else np.zeros(len(self.logs)))
        output_max = max(float(values.max()) - shift
                         for values, shift in zip(measured, self.aligned))
        output_min = min(float(values.min()) - shift
                         for values, shift in zip(measured, self.aligned))
        if output_max == output_min:
            raise DataError("the output is constant after the warm-up: there is nothing to fit")
        self.output_center = 0.5 * (output_max + output_min)
        self.output_scale = 0.5 * (output_max - output_min)
        for log, shift in zip(self.logs, self.aligned):
            log.normalized_output = ((log.displacement - shift - self.output_center)
                                     / self.output_scale)

    def _deadzone_starts(self, placements) -> list:
        """The start inverse dead-zone breakpoints (normalized): the user's, or one per
        placement, from the fitted samples' outputs."""
        settings = self.settings
        if settings.deadzone_thresholds is not None:
            return [np.array(settings.deadzone_thresholds) / self.output_scale]
        fitted_output = np.concatenate(
            [log.normalized_output[log.warmup:] for log in self.logs])
        return [
            uniform_deadzone_thresholds(settings.deadzone_order, 1.0)
            if placement == "uniform"
            else quantile_deadzone_thresholds(settings.deadzone_order, fitted_output)
            for placement in placements
        ]

    def _starts(self, play_starts, deadzone_starts, warm_starts) -> list:
        """The (play, dead-zone) start pairs; under optimize without given thresholds, the
        warm starts adapted to the orders after the placements."""
        settings = self.settings
        starts = [(play_starts[min(k, len(play_starts) - 1)],
                   deadzone_starts[min(k, len(deadzone_starts) - 1)])
                  for k in range(max(len(play_starts), len(deadzone_starts)))]
        if self.method == "optimize" and settings.play_thresholds is None and \
                settings.deadzone_thresholds is None:
            for play_start, deadzone_start in warm_starts:
                adapted = adapted_thresholds(
                    np.asarray(play_start, dtype=np.float64) / self.input_scale,
                    np.asarray(deadzone_start, dtype=np.float64) / self.output_scale,
                    settings.play_order, settings.deadzone_order)
                if adapted is not None:
                    starts.append(adapted)
        return starts

    def _choose_rows(self):
        """The fitted rows: every log's fine rows (every ``fit_stride``-th sample after its
        warm-up) and their every ``coarse_stride``-th (the QP's and the starts'), their
        targets, the inputs the plays need at them, and each row's weight."""
        settings = self.settings
        n_fit = sum(log.fitted_end - log.warmup for log in self.logs)
        self.fit_stride = 1 if settings.max_fit_samples == 0 else max(
            1, int(np.ceil(n_fit / settings.max_fit_samples)))
        for log in self.logs:
            log.fine_rows = slice(log.warmup, log.fitted_end, self.fit_stride)
        fine_counts = [len(range(log.n)[log.fine_rows]) for log in self.logs]
        self.coarse_stride = max(1, int(np.ceil(sum(fine_counts) / _MULTISTART_MAX_ROWS)))
        # every log's coarse rows are its fine rows' every coarse_stride-th
        first_rows = np.concatenate([[0], np.cumsum(fine_counts)[:-1]]).astype(np.int64)
        self.coarse_in_fine = (slice(None, None, self.coarse_stride) if len(self.logs) == 1
                               else np.concatenate([
                                   first + np.arange(0, count, self.coarse_stride)
                                   for first, count in zip(first_rows, fine_counts)]))
        #: the log each fine row belongs to
        self.log_of_fine_row = np.repeat(np.arange(len(self.logs)), fine_counts)
        # the targets: the (aligned) normalized outputs at the fine rows; per-log offsets fitted
        # later shift them (rows(shifts=...))
        self.fine_target = np.ascontiguousarray(np.concatenate(
            [log.normalized_output[log.fine_rows] for log in self.logs]))
        self.coarse_target = np.ascontiguousarray(self.fine_target[self.coarse_in_fine])
        # the inputs reduced to what the plays need to give their outputs at the fine (or the
        # coarse) rows: those rows and the turning points; the same outputs to the bit
        self.fine_input = SampledSignal.concatenate(
            SampledSignal(log.fitted_input, log.fine_rows) for log in self.logs)
        self.coarse_input = SampledSignal.concatenate(
            SampledSignal(log.fitted_input,
                          slice(log.warmup, log.fitted_end,
                                self.fit_stride * self.coarse_stride))
            for log in self.logs)
        # rows weighted so that each log counts by its samples (1) or equally
        if settings.log_weighting == "equal" and len(self.logs) > 1:
            share = sum(fine_counts) / (len(self.logs) * np.array(fine_counts, dtype=float))
            self.fine_row_scale = np.sqrt(share)[self.log_of_fine_row]
            self.coarse_row_scale = self.fine_row_scale[self.coarse_in_fine]
        else:
            self.fine_row_scale = self.coarse_row_scale = None

    def _check_sensor_signs(self):
        """Refuses a log whose output falls as its input rises (an MPIM is increasing)."""
        # on the fit subsample (the sign of a correlation needs no million samples), log by
        # log: runs at other levels would otherwise correlate across the gap between them
        for log in self.logs:
            sampled_input = log.normalized_input[log.fine_rows]
            sampled_output = log.normalized_output[log.fine_rows]
            if np.ptp(sampled_input) > 0 and np.ptp(sampled_output) > 0:
                correlation = float(np.corrcoef(sampled_input, sampled_output)[0, 1])
                if correlation < 0:
                    prefix = "" if len(self.logs) == 1 else f"{log.name}: "
                    raise DataError(
                        f"{prefix}the output falls as the input rises (correlation "
                        f"{correlation:.2f}), but an MPIM is increasing: is the sensor's sign "
                        "flipped? Negate the output column"
                    )

    def _choose_solvers(self):
        """The QPs for these orders (the fitted model's and the search's), the QP's passes
        and the box on the slopes."""
        settings = self.settings
        self.qp = model_qp(settings.play_order, settings.deadzone_order, settings.epsilon,
                           settings.qp_modeler)
        self.search_qp = threshold_search_qp(settings.play_order, settings.deadzone_order,
                                             settings.epsilon)
        # one pass is enough when the refinement fits sigma again
        self.qp_passes = 1 if settings.refine else QP_RECENTRING_PASSES
        # the box on the slopes: the same for every candidate's thresholds (read-only, shared)
        self.slope_bounds = SlopeLayout(settings.play_order, settings.deadzone_order,
                                        np.zeros(2 * settings.deadzone_order + 1)
                                        ).bounds(settings.epsilon)
        for bound in self.slope_bounds:
            bound.flags.writeable = False

    def lag_warnings(self) -> list:
        """What the lag fitted through has to say against the logs' sampling: a warning when
        it is so slow that inverting it amplifies the sensor noise more than
        :data:`_LAG_NOISE_GAIN_WARNED`."""
        bandwidth_per_s = self.settings.bandwidth_per_s
        if bandwidth_per_s is None:
            return []
        dt = median_step(self.logs)
        gain = noise_gain(dt, bandwidth_per_s)
        if not gain > _LAG_NOISE_GAIN_WARNED:
            return []
        return [warned("lag_slow", f"lambda* = {bandwidth_per_s:.4g} 1/s is slow against the "
                       f"sampling (a time constant of {1.0 / (bandwidth_per_s * dt):.3g} "
                       "samples), so the quasi-static output the model is fitted to amplifies "
                       f"the sensor noise {gain:.3g}x (msmatool dynamics measures lambda*)")]

    @property
    def per_log_offsets(self) -> bool:
        return self.settings.offsets == "per-log" and len(self.logs) > 1

    def _choose_warmup(self, play_starts):
        """Each log's warm-up; with two starts (optimize, automatic warm-up) the later of the
        two that forget, and the search then refuses every candidate whose widest play
        forgets later still in any log, so the fitted samples never change and the model has
        forgotten on every one. Refuses too few samples after them."""
        settings = self.settings
        forgetting_everywhere = True
        for log in self.logs:
            resolved = [resolve_warmup(log.time, log.normalized_input, play_start,
                                       settings.warmup_s)
                        for play_start in play_starts]
            forgetting = [entry for entry in resolved if entry[1] is None]
            log.warmup, warning = max(forgetting or resolved, key=lambda entry: entry[0])
            forgetting_everywhere = forgetting_everywhere and bool(forgetting)
            if warning:
                self.warnings.append(warning if len(self.logs) == 1
                                     else f"{log.name}: {warning}")
        self.limit_forgetting = settings.warmup_s is None and forgetting_everywhere
        if len(self.logs) > 1:
            for log in self.logs:
                left = log.fitted_end - log.warmup
                if left < _LEAST_SAMPLES_PER_LOG:
                    elapsed = (settings.warmup_s if settings.warmup_s is not None
                               else log.time[min(log.warmup, log.n - 1)] - log.time[0])
                    raise TooFewSamplesError(
                        f"{log.name}: {left} sample(s) remain after its {elapsed:g} s "
                        f"warm-up; every log fitted needs {_LEAST_SAMPLES_PER_LOG} at least "
                        "(a shorter warm-up, or leave the log out)")
        n_fit = sum(log.fitted_end - log.warmup for log in self.logs)
        if len(self.logs) == 1:
            log = self.logs[0]
            seconds = (settings.warmup_s if settings.warmup_s is not None  # as the user gave it
                       else log.time[min(log.warmup, log.n - 1)] - log.time[0])
            elapsed = f"the {seconds:g} s warm-up"
        else:
            elapsed = "the warm-ups"
        if settings.bandwidth_per_s is not None:
            elapsed += " (and the last sample, which the lag scores but cannot fit)"
        if n_fit < _SAMPLES_PER_PARAMETER * settings.parameter_count:
            self.warnings.append(warned(
                "few_samples", f"only {n_fit} samples remain after {elapsed} for "
                f"{settings.parameter_count} parameters, so the model may not generalize "
                "(fewer or narrower plays forget sooner)"))
        if n_fit < settings.parameter_count + 1:
            raise TooFewSamplesError(
                f"only {n_fit} samples remain after {elapsed}, fewer than the "
                f"{settings.parameter_count + 1} needed for {settings.parameter_count} "
                "parameters"
            )

    def admissible(self, play_thresholds) -> bool:
        """A play-threshold candidate of the search: its widest play must move (r_N < 1,
        normalized) and, with the automatic warm-up, forget by the fitted samples' start in
        every log."""
        if play_thresholds[-1] >= 1.0:
            return False
        if not self.limit_forgetting:
            return True
        for log in self.logs:
            sample = forgetting_sample(log.normalized_input, play_thresholds)
            if sample is None or sample > log.warmup:
                return False
        return True

    def rows(self, plays, coarse=False, shifts=None) -> FitRows:
        """The rows an objective runs on: plays, target (the outputs less each log's offset
        shift, when given: the per-log offsets, normalized) and row scale."""
        if shifts is None:
            target = self.coarse_target if coarse else self.fine_target
        else:
            target = self.fine_target - shifts[self.log_of_fine_row]
            target = np.ascontiguousarray(target[self.coarse_in_fine] if coarse else target)
        return FitRows(plays, target, self.coarse_row_scale if coarse else self.fine_row_scale)
