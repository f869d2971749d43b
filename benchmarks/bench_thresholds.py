"""Threshold placement, cross-run validation and order choice on the measured piezo logs.

    python benchmarks/bench_thresholds.py [--data ../shared/data/piezo-aye-ang]

Issue 6's figures, with every setting spelled out:
- on Model_Vi_Do.dat (input column 0, output column 4, 200 Hz, N = 5, L = 3, metrics after
  the first second): nrmse and max error with --thresholds uniform, quantile and optimize, the
  time each takes, and optimize's reduction against uniform (target >= 20 %, and <= 0.43 %);
- the same models validated on Test_Vi_Do_Di.dat (ramps and holds the model never saw; target
  <= 1.86 %), with the mean error between the runs and the nrmse without it;
- --orders auto chosen by that validation (uniform and optimize), and its table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "piezo-aye-ang"


def load(path: Path):
    from msmatool.formats.logs import extract_signals, read_table

    log = extract_signals(read_table(str(path)), {"input": "0", "output": "4"}, rate_hz=200.0)
    return log.time, log.values["input"], log.values["output"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--skip-orders", action="store_true", help="Skip the --orders auto runs.")
    args = parser.parse_args()

    from msmatool.hysteresis.identification import IdentificationSettings, identify
    from msmatool.hysteresis.validation import select_orders, validate_log

    fit_log = load(args.data / "Model_Vi_Do.dat")
    test_log = load(args.data / "Test_Vi_Do_Di.dat")

    def validate(model):
        return validate_log(model, *test_log, source="Test_Vi_Do_Di.dat", warmup_s=1.0)

    identify(*fit_log, IdentificationSettings(warmup_s=1.0, threshold_method="optimize",
                                              threshold_evaluations=5))  # compile the kernels
    print("Model_Vi_Do.dat, N = 5, L = 3, metrics after 1 s; validated on Test_Vi_Do_Di.dat")
    print(f"{'thresholds':<11}{'nrmse %':>9}{'max %rng':>10}{'time s':>8}   "
          f"{'val nrmse %':>11}{'val max %':>10}{'mean err um':>12}{'w/o mean %':>11}")
    nrmse = {}
    for method in ("uniform", "quantile", "optimize"):
        start = time.perf_counter()
        result = identify(*fit_log, IdentificationSettings(
            play_order=5, deadzone_order=3, warmup_s=1.0, threshold_method=method))
        elapsed = time.perf_counter() - start
        model = result.model
        probe = np.linspace(fit_log[2].min(), fit_log[2].max(), 2001)
        round_trip = np.max(np.abs(model.predict(model.inverse().compensate(probe)) - probe))
        assert model.is_invertible() and round_trip <= 1e-9 * np.ptp(probe), method
        check = validate(model)
        nrmse[method] = result.fit.nrmse_percent
        print(f"{method:<11}{result.fit.nrmse_percent:9.3f}"
              f"{result.fit.max_error_percent_of_range:10.3f}{elapsed:8.2f}   "
              f"{check.fit.nrmse_percent:11.3f}{check.fit.max_error_percent_of_range:10.2f}"
              f"{check.mean_error:12.3f}{check.nrmse_without_mean_error_percent:11.3f}")
    reduction = 100.0 * (1.0 - nrmse["optimize"] / nrmse["uniform"])
    print(f"optimize against uniform: nrmse {nrmse['uniform']:.3f} % -> {nrmse['optimize']:.3f} %"
          f" ({reduction:.1f} % lower; target >= 20 % and <= 0.43 %); every model invertible "
          "and round-trips within 1e-9 of the range")

    if args.skip_orders:
        return
    for method in ("uniform", "optimize"):
        start = time.perf_counter()
        selection = select_orders(
            fit_log, validate, IdentificationSettings(warmup_s=1.0, threshold_method=method),
            range(1, 13) if method == "uniform" else range(1, 9),
            range(0, 7) if method == "uniform" else range(0, 4), penalty=0.01)
        elapsed = time.perf_counter() - start
        chosen = selection.candidates[selection.chosen]
        check = selection.validation
        best = min(selection.candidates, key=lambda c: c.validation_nrmse_percent)
        print(f"\n--orders auto --thresholds {method} ({len(selection.candidates)} candidates, "
              f"{elapsed:.0f} s): N = {chosen.play_order}, L = {chosen.deadzone_order}, fit "
              f"{chosen.fit_nrmse_percent:.3f} %, validation {check.fit.nrmse_percent:.3f} % "
              f"(mean error {check.mean_error:+.3f} um, {check.nrmse_without_mean_error_percent:.3f}"
              f" % without it); lowest validation nrmse of any candidate {best.validation_nrmse_percent:.3f} %"
              f" (N = {best.play_order}, L = {best.deadzone_order})")


if __name__ == "__main__":
    main()
