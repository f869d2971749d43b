"""Every warning msmatool gives, by key: what it means for the result, and what to do about it.

A warning is one line on stderr (``Warning: ...``, even with ``--quiet``) and an entry of a
result's ``warnings``. Each is made by :func:`warned` from what happened (the text of the site
that found it, with its numbers) and the key's entry in :data:`ADVICE`: whether the result can
be trusted, then what to do. tests/test_warning_texts.py checks that every warning of the
package is made here, and that every entry says both.
"""

from __future__ import annotations

#: key -> (whether the result can be trusted, what to do): short clauses, no line breaks
ADVICE = {
    # the log as read (formats/logs)
    "nan_dropped": ("the result rests on the rows left",
                    "if they are many, look at the log there (or --nan interpolate)"),
    "nan_interpolated": ("the values there are straight lines between their neighbours",
                         "if they are many, look at the log there (or --nan drop)"),
    "resampled": ("the signals are interpolated onto the grid, as exact as the log's sampling",
                  "if the log should have been uniform, check its time column"),
    # warm-up and samples
    "warmup_never_forgets": (
        "the metrics include the plays' unknown initial state, so they may be worse than the "
        "model", "give --warmup SECONDS, or use a log that swings over its whole range first"),
    "few_samples": ("validate the model before you use it",
                    "use a longer log, a shorter --warmup or lower orders"),
    # the fit itself
    "qp_status": ("the weights may not be the optimum",
                  "check the fit's metrics; try --qp-modeler cvxpy"),
    "refinement_stopped": ("the model is usable but not fully refined",
                           "check its metrics, or raise max_iterations in a -c file"),
    "unreached_breakpoints": (
        "the model holds within the output range the log covers, not beyond it",
        "to use it further out, identify on a log that drives the actuator further, or with "
        "a lower --deadzone-order"),
    "slopes_at_bound": (
        "predictions are fine; the inverse is steep there, so compensation is sensitive",
        "check compensate --check there, or try lower orders"),
    "glitches": ("the fit is robust to a few such samples",
                 "check the log at those times; many of them may mean a poor model instead"),
    "lag_slow": ("the model may have fitted noise", "check lambda* on a step response"),
    "lag_none_better": ("the lag found is not the actuator's",
                        "give --bandwidth-per-s none"),
    "lag_at_edge": ("the lag is at best a bound",
                    "give --bandwidth-per-s with a value outside the range searched"),
    # temperature families
    "outside_knots": ("the model there is the nearest knot's, an extrapolation",
                      "add a log at those temperatures, or knots that span them"),
    # compensate
    "desired_outside_range": ("the command there is an extrapolation of the model",
                              "keep the desired displacement within the identified range"),
    "input_outside_range": ("the actuator was never driven there, so the model is unproven",
                            "check the command against the actuator's limits before you use it"),
    # control: gains, plants, references, runs
    "gains_other_model": ("the gains may not suit this model",
                          "tune again for it (msmatool tune)"),
    "gains_other_plant": ("the gains may not suit this plant",
                          "tune again on it (msmatool tune)"),
    "reference_unreachable": ("the tracking error there is the plant's limit, not the "
                              "controller's", "keep the reference within the plant's reach"),
    "run_other_model": ("the replay does not check this model against the record",
                        "replay with the model the run was recorded with"),
    "run_sha_unreadable": ("the replay runs, unchecked", "check the run file's first line"),
    # outputs, dynamics, predict, report
    "large_csv": ("the table is complete and exact", "write it compressed if its size matters"),
    "dynamics_other_lag": ("the model's loops were fitted through the other lag",
                           "identify again with the new lambda* as the message says"),
    "measured_constant": ("the prediction is written, but nothing on this log judges it",
                          "predict a log whose displacement moves to see how good it is"),
    "markdown_figures": ("the page is complete but for its figures",
                         "give --figures FOLDER to write the figures and link them"),
}


def warned(key: str, what: str) -> str:
    """The warning ``what`` (what happened, one line) with its key's advice:
    ``what: trust; what to do``.

    Raises
    ------
    KeyError
        A key that :data:`ADVICE` does not hold.
    """
    trust, action = ADVICE[key]
    return f"{what}: {trust}; {action}"
