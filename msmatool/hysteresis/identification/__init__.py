"""Identification of an MPIM from current/displacement logs (docs/design.md §4), stage by stage.

Three stages, and a fourth when the thresholds are optimized:

1. thresholds placed (:mod:`msmatool.hysteresis.thresholds`): ``uniform``, the a-priori rule
   r_j = j/(N+1) max|i - i_0|, d'_{±l} = ±l/(L+1) max|x - sigma_0| (output units, relative to
   sigma); ``quantile``, from the input's reversal amplitudes and the output's distribution;
   or the user's own. With ``optimize`` they are only the start of an outer search of the
   thresholds whose every candidate gets its weights from the QP of stage 2 (variable
   projection);
2. Kuhnen's linear-in-the-parameters error solved as a convex QP (4.6)-(4.7) on its Gram
   matrix, with w'_0 = 1 and the invertibility constraints as linear inequalities; sigma is
   re-centred from its constant and the QP repeated;
3. an output-error refinement (4.8)-(4.11) over the slopes and sigma, by a bounded
   Levenberg–Marquardt that keeps the invertibility constraints at every iterate; several
   seeded starts, the best kept; least squares or Huber's loss;
4. with ``optimize``, the same refinement over slopes and thresholds together.

Residuals beyond 8 robust scales are reported as glitches (sample, time, value).

The rooms, in the order the data go through them:

- ``fit_settings``: :class:`IdentificationSettings`, what the user chooses;
- ``prepared_log``, ``prepared_problem``: the logs checked and normalized, the start
  thresholds, the warm-ups and the rows fitted (:class:`PreparedProblem`);
- ``qp_base``, ``qp_clarabel``, ``qp_cvxpy``, ``qp_slope_box``: the QP (4.7) and its three
  formulations; ``qp_weights``: stage 2 on a prepared problem;
- ``refinement``: stages 3 and 4, and the ``optimize`` search; ``log_offsets``: per-log
  offsets;
- ``fitted_result``, ``result_types``, ``glitches``: what the caller gets;
- ``lag_search``: lambda* searched by whole fits;
- ``entry_points``: :func:`identify`, :func:`identify_logs`, :func:`fit_with_problem`.
"""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "fit_settings": ("IdentificationSettings", "ProgressCallback", "BANDWIDTH_AUTO",
                     "QP_MODELERS", "OFFSET_MODES", "LOG_WEIGHTINGS"),
    "result_types": ("IdentificationResult", "PerLogMetrics", "ScreenedStart",
                     "RefinementReport", "ThresholdSearch", "fit_block"),
    "glitches": ("Glitches", "find_glitches", "GLITCH_SCALES"),
    "prepared_problem": ("PreparedProblem",),
    "fitted_result": ("at_bound_warning", "pooled_fit"),
    "refinement": ("rescale_huber",),
    "lag_search": ("search_lag", "bandwidth_search_warnings"),
    "entry_points": ("identify", "identify_logs", "fit_with_problem", "FitWithProblem"),
})
