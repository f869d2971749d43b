"""The report layer: figures chosen from the data, the self-contained HTML page, Markdown,
JSON and the figure files, on the demo's model, open-loop log and runs."""

import base64
import dataclasses
import gzip
import json
import re

import numpy as np
import pandas as pd
import pytest

from .cli_helpers import read_output_csv

from msmatool.control.simulation import RunResult
from msmatool.control.tracking import is_step_reference, settled_mask, temperature_phases
from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ConfigError, DataError
from msmatool.formats.modelfile import read_model
from msmatool.hysteresis.metrics import fit_metrics
from msmatool.report import ModelEntry, RunEntry, analyse_run, build_report

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RUNS = ("run_steps", "run_sines", "run_sines_no_adapt")
EXPECTED_FIGURES = [
    "fit-model", "inverse-model",
    "steps-run_steps", "adaptation-run_steps", "current-run_steps",
    "sines-run_sines", "adaptation-run_sines", "current-run_sines",
    "sines-run_sines_no_adapt", "adaptation-run_sines_no_adapt", "current-run_sines_no_adapt",
]
EXPECTED_TABLES = ["identification", "tracking", "adaptive_vs_fixed"]
#: the demo's own report.html, which adds the temperature family and its runs
DEMO_PAGE_FIGURES = [
    "fit-model", "inverse-model", "family-family", "family-loops-family",
    *EXPECTED_FIGURES[2:],
    "sines-run_sines_family", "adaptation-run_sines_family", "current-run_sines_family",
    "sines-run_sines_family_no_adapt", "adaptation-run_sines_family_no_adapt",
    "current-run_sines_family_no_adapt",
]


@pytest.fixture(scope="module")
def demo(demo_output):
    folder, summary = demo_output
    # the demo writes its runs gzipped; these tests edit their text, so each gets a plain
    # copy beside it (test_the_report_reads_the_demos_gzipped_runs reads the .csv.gz)
    for packed in folder.glob("run_*.csv.gz"):
        packed.with_suffix("").write_bytes(gzip.decompress(packed.read_bytes()))
    return folder, summary


@pytest.fixture(scope="module")
def model_entry(demo):
    folder, _ = demo
    log = pd.read_csv(demo_data_path("msma_openloop.csv"))
    return ModelEntry("model.json", read_model(str(folder / "model.json")),
                      time=log["time [s]"].to_numpy(), current=log["current [A]"].to_numpy(),
                      displacement=log["displacement [um]"].to_numpy())


@pytest.fixture(scope="module")
def tables(demo):
    folder, _ = demo
    return {name: read_output_csv(folder / f"{name}.csv") for name in RUNS}


@pytest.fixture(scope="module")
def run_entries(tables):
    return [RunEntry.from_table(f"{name}.csv", tables[name]) for name in RUNS]


def test_a_run_from_pandas_takes_the_names_with_their_units(demo, run_entries):
    # pandas keeps a run CSV's units in its column names: "time [s]", "position [um]"
    folder, _ = demo
    raw = pd.read_csv(folder / "run_steps.csv", comment="#")
    assert "position [um]" in raw.columns
    entry = RunEntry.from_table("run_steps.csv", raw)
    np.testing.assert_array_equal(entry.time, run_entries[0].time)
    assert entry.columns.keys() == run_entries[0].columns.keys()
    np.testing.assert_array_equal(entry.columns["position"], run_entries[0].columns["position"])
    twice = raw.rename(columns={"desired [um]": "position [mm]"})
    with pytest.raises(DataError, match="column 'position' is given twice"):
        RunEntry.from_table("twice.csv", twice)


@pytest.fixture(scope="module")
def report(model_entry, run_entries):
    return build_report([model_entry], run_entries, title="Demo <report>")


@pytest.fixture(scope="module")
def page(report):
    return report.html()


def test_figures_are_chosen_from_the_data(report):
    assert [figure.key for figure in report.figures] == EXPECTED_FIGURES
    assert [table.key for table in report.tables] == EXPECTED_TABLES


def test_page_embeds_every_figure_with_its_caption(report, page):
    images = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == page.count("<img") == len(EXPECTED_FIGURES)
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page, flags=re.S)
    assert len(captions) == len(EXPECTED_FIGURES)
    for number, (figure, data, caption) in enumerate(zip(report.figures, images, captions), 1):
        png = base64.b64decode(data, validate=True)
        assert png.startswith(PNG_SIGNATURE)
        assert png == figure.png
        assert caption.startswith(f"Figure {number}. ")
        assert len(figure.caption) > 60
        assert f'id="figure-{figure.key}"' in page


def test_page_has_every_table(report, page):
    assert page.count("<table") == len(EXPECTED_TABLES)
    for number, table in enumerate(report.tables, 1):
        start = page.index(f'<table id="table-{table.key}">')
        body = page[start:page.index("</table>", start)]
        assert f"<caption>Table {number}. " in body
        assert body.count("<tr>") == len(table.rows) + 1
        for name in table.header:
            assert name.replace("_", "_<wbr>") in body
    assert "Demo &lt;report&gt;" in page and "Demo <report>" not in page


def test_page_is_self_contained(page):
    assert "http://" not in page and "https://" not in page
    assert "<script" not in page and "<link" not in page and "url(" not in page
    assert "@import" not in page
    sources = re.findall(r'src="([^"]*)"', page)
    assert sources and all(source.startswith("data:image/png;base64,") for source in sources)
    assert page.startswith("<!DOCTYPE html>") and "<style>" in page


def test_captions_state_the_numbers(report, model_entry, demo):
    _, summary = demo
    document = model_entry.document
    start = int(np.searchsorted(model_entry.time - model_entry.time[0],
                                document.fit["warmup_s"] * (1 - 1e-12)))
    predicted = document.model.predict(model_entry.current)
    fit = fit_metrics(model_entry.displacement[start:], predicted[start:])
    caption = report.figure("fit-model").caption
    assert f"percent model error 100·max|x − x̂|/max|x| = {fit.max_error_percent_of_peak:.3g} %" \
        in caption
    assert f"nrmse {fit.nrmse_percent:.3g} %" in caption
    # the log is the identification log: the same numbers as the model file's fit block
    assert fit.nrmse_percent == pytest.approx(document.fit["nrmse_percent"], rel=1e-9)

    # the run CSVs hold every 10th step: the band the report finds there
    band = recorded_metrics(run_entries_by_name(report_runs(demo))["run_steps.csv"],
                            "steps")["steady_state_band"]
    steps = report.figure("steps-run_steps").caption
    assert f"max|e_T| = {band:.3g} µm, inside the ±2 µm band" in steps
    sines = report.figure("sines-run_sines").caption
    assert "heating starts at 80 s, ends at 140 s" in sines
    # the record ends one step of the cooling ramp above 22 °C (22.0025): back by then
    assert "cooling ends at 200 s" in sines and "not back" not in sines
    assert "Every estimate is constant" in report.figure("adaptation-run_sines_no_adapt").caption
    assert "Every estimate is constant" not in report.figure("adaptation-run_sines").caption
    assert "limits -2 / 2 A" in report.figure("current-run_steps").caption
    assert "134.5…448 µm" in report.figure("inverse-model").caption


def report_runs(demo):
    folder, _ = demo
    return {name: read_output_csv(folder / f"{name}.csv") for name in RUNS}


def run_entries_by_name(frames):
    return {f"{name}.csv": frame for name, frame in frames.items()}


def recorded_metrics(frame, kind):
    """The simulation's metric function on the CSV's (thinned) samples."""
    from msmatool.control.simulation import tracking_metrics
    from msmatool.formats.config import load_config, scenario_settings

    scenario = scenario_settings(load_config(None, kind))
    return tracking_metrics(frame["time"].to_numpy(), frame["desired"].to_numpy(),
                            frame["position_true"].to_numpy(), scenario, 0.0)


def test_tracking_metrics_agree_with_the_simulation(report, demo):
    _, summary = demo
    rows = {row["run"]: row for row in report.table("tracking").records()}
    frames = report_runs(demo)
    for name in RUNS:
        simulated = summary.control[name.removeprefix("run_")]  # on every step
        expected = recorded_metrics(frames[name], "steps" if "steps" in name else "sines")
        row = rows[f"{name}.csv"]
        assert row["position"] == "position_true"
        for metric in ("rms_tracking_error", "max_abs_tracking_error", "steady_state_band",
                       "rms_room", "rms_heating", "rms_cooling"):
            if metric in simulated:
                # the same function on the same samples: equal; on every step: close
                assert row[metric] == pytest.approx(expected[metric], rel=1e-6), (name, metric)
                assert row[metric] == pytest.approx(simulated[metric], rel=0.1), (name, metric)
            else:
                assert row[metric] is None, (name, metric)
        assert row["saturation_fraction"] == 0.0
    assert [rows[f"{name}.csv"]["estimates"] for name in RUNS] == ["adaptive", "adaptive",
                                                                   "fixed"]


def test_adaptive_against_fixed_compensator(report):
    rows = report.table("adaptive_vs_fixed").records()
    assert {row["metric"] for row in rows} == {"rms_tracking_error", "rms_room", "rms_heating",
                                                "rms_cooling"}
    for row in rows:
        assert (row["adaptive_run"], row["fixed_run"]) == ("run_sines.csv",
                                                           "run_sines_no_adapt.csv")
        assert row["ratio"] == pytest.approx(row["adaptive"] / row["fixed"])
    heating = next(row for row in rows if row["metric"] == "rms_heating")
    assert heating["ratio"] < 0.5


def test_identification_table_is_the_fit_block(report, model_entry):
    row, validation = report.table("identification").records()
    fit = model_entry.document.fit
    assert row["model"] == "model.json" and row["data"] == "identification"
    # the demo's model file carries its validation on msma_validation.csv: the second row
    assert validation["model"] == "model.json" and validation["data"] == "validation"
    for key in ("samples", "nrmse_percent", "max_error_percent_of_range",
                "max_error_percent_of_peak", "rms_error", "fit_percent"):
        assert row[key] == fit[key]
        assert validation[key] == fit["validation"][key]


def test_validation_block_adds_a_row(model_entry):
    fit = dict(model_entry.document.fit)
    fit["validation"] = {"samples": 10000, "nrmse_percent": 1.05, "rms_error": 2.7}
    document = dataclasses.replace(model_entry.document, fit=fit,
                                   units={"input": "V", "output": "um"})
    report = build_report([ModelEntry("piezo.json", document)], [])
    assert [figure.key for figure in report.figures] == ["inverse-piezo"]
    assert [table.key for table in report.tables] == ["identification"]
    rows = report.table("identification").records()
    assert [row["data"] for row in rows] == ["identification", "validation"]
    assert rows[1]["nrmse_percent"] == 1.05 and rows[1]["fit_percent"] is None
    assert "V" in report.figure("inverse-piezo").caption.split("voltage spans")[1]


def test_orders_block_adds_a_figure_of_the_candidates(model_entry):
    candidates = [{"play_order": N, "deadzone_order": L, "parameters": N + 2 * L + 2,
                   "fit_nrmse_percent": 1.0, "validation_nrmse_percent": 2.0 + 0.1 * N - 0.2 * L,
                   "score": 2.0 + 0.1 * N - 0.2 * L} for N in (1, 2, 3) for L in (0, 1)]
    fit = dict(model_entry.document.fit)
    fit["orders"] = {"penalty_per_parameter": 0.01, "candidates": candidates, "skipped": [],
                     "chosen": {"play_order": 1, "deadzone_order": 1}}
    fit["validation"] = {"source": "second.csv", "samples": 10, "nrmse_percent": 1.9}
    document = dataclasses.replace(model_entry.document, fit=fit)
    report = build_report([ModelEntry("auto.json", document)], [])
    assert [figure.key for figure in report.figures] == ["inverse-auto", "orders-auto"]
    caption = report.figure("orders-auto").caption
    assert "6 candidates, validated on second.csv" in caption
    assert "the outlined N = 1, L = 1 has the lowest score" in caption
    assert "(1 + 0.01 × parameters)" in caption
    del fit["orders"]["chosen"]
    with pytest.raises(DataError, match="fit.orders block is malformed"):
        build_report([ModelEntry("auto.json", dataclasses.replace(document, fit=fit))], [])


def test_markdown(report):
    text = report.markdown()
    assert text.startswith("# Demo <report>\n")
    for number, figure in enumerate(report.figures, 1):
        assert f"![{figure.key}](figures/{figure.key}.png)" in text
        assert f"**Figure {number}.** " in text
    for number, table in enumerate(report.tables, 1):
        assert f"**Table {number}.** " in text
        header = "| " + " | ".join(name.replace("_", "\\_") for name in table.header) + " |"
        index = text.index(header)
        lines = text[index:].split("\n\n")[0].splitlines()
        assert len(lines) == len(table.rows) + 2
        assert all(line.count(" | ") == len(table.header) - 1 for line in lines[2:])
    assert "base64" not in text


def test_to_dict_is_json_ready(report):
    data = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert data["title"] == "Demo <report>"
    assert [figure["key"] for figure in data["figures"]] == EXPECTED_FIGURES
    assert all(figure["caption"] and figure["file"] == f"figures/{figure['key']}.png"
               for figure in data["figures"])
    tables = {table["key"]: table for table in data["tables"]}
    assert list(tables) == EXPECTED_TABLES
    tracking = tables["tracking"]
    assert [row["run"] for row in tracking["rows"]] == [f"{name}.csv" for name in RUNS]
    assert tracking["rows"][0]["steady_state_band"] > 0
    assert tracking["rows"][1]["steady_state_band"] is None
    assert set(tracking["rows"][0]) == set(tracking["columns"])


def test_write_figures(report, tmp_path):
    paths = report.write_figures(tmp_path)
    assert [path.name for path in paths] == [f"{key}.png" for key in EXPECTED_FIGURES]
    for path, figure in zip(paths, report.figures):
        assert path.read_bytes() == figure.png
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)
    with pytest.raises(DataError, match="no such folder"):
        report.write_figures(tmp_path / "missing")


def test_a_report_needs_a_model_or_a_run():
    with pytest.raises(DataError, match="a report needs at least one model or run"):
        build_report([], [])


def test_run_missing_a_required_column(tables):
    table = tables["run_steps"].drop(columns=["desired"])
    with pytest.raises(DataError, match=r"run 'broken.csv': no 'desired' column \(a run needs "
                                        r"reference, desired, position, input"):
        RunEntry.from_table("broken.csv", table)
    with pytest.raises(DataError, match="no 'time' column"):
        RunEntry.from_table("broken.csv", tables["run_steps"].drop(columns=["time"]))
    short = {"time": np.arange(5.0), "reference": np.zeros(5), "desired": np.zeros(5),
             "position": np.zeros(4), "current": np.zeros(5)}
    with pytest.raises(DataError, match="'position' has shape"):
        RunEntry.from_table("short", short)
    short["position"] = np.array([0, 0, np.nan, 0, 0])
    with pytest.raises(DataError, match="'position' is not finite at sample 2"):
        RunEntry.from_table("nan", short)


def test_model_entry_needs_the_whole_log(model_entry):
    with pytest.raises(DataError, match="displacement missing"):
        ModelEntry("m", model_entry.document, time=model_entry.time,
                   current=model_entry.current)


def test_adaptation_figure_needs_estimates_and_limits_are_checked(tables):
    table = tables["run_steps"].iloc[:1200]
    plain = table[["time", "reference", "desired", "position", "input"]]
    report = build_report([], [RunEntry.from_table("plain", plain)])
    # no model: units A / um, no estimate column, so no adaptation figure
    assert [figure.key for figure in report.figures] == ["steps-plain", "current-plain"]
    (row,) = report.table("tracking").records()
    assert row["position"] == "position" and row["estimates"] is None
    assert "µm" in report.figure("steps-plain").caption
    with pytest.raises(ConfigError, match="current_limits"):
        build_report([], [RunEntry.from_table("plain", plain)], current_limits=(2.0, -2.0))
    with pytest.raises(ConfigError, match="settle_s"):
        build_report([], [RunEntry.from_table("plain", plain)], settle_s=0)


def test_svg_figures_are_written_beside_the_pngs(tables, tmp_path):
    table = tables["run_steps"].iloc[:600][["time", "reference", "desired", "position",
                                            "input", "sigma_hat"]]
    report = build_report([], [RunEntry.from_table("short.csv", table)], svg=True)
    assert [figure.key for figure in report.figures] == ["steps-short", "adaptation-short",
                                                         "current-short"]
    assert all(figure.svg.lstrip().startswith("<?xml") for figure in report.figures)
    names = [path.name for path in report.write_figures(tmp_path)]
    assert names == [f"{figure.key}.{ext}" for figure in report.figures for ext in ("png", "svg")]
    # the page still embeds only the PNGs
    assert "<svg" not in report.html()


def test_run_from_a_result_and_saturation(tables):
    table = tables["run_steps"].iloc[:1200]
    columns = {name: table[name].to_numpy() for name in table if name != "time"}
    columns["input"] = np.clip(columns["input"], -0.5, 0.5)
    run = RunEntry.from_result("clipped", RunResult(table["time"].to_numpy(), columns, {}))
    analysis = analyse_run(run, current_limits=(-0.5, 0.5))
    expected = np.mean(np.abs(columns["input"]) >= 0.5)
    assert expected > 0
    assert analysis.metrics["saturation_fraction"] == pytest.approx(expected)
    assert analysis.steps and analysis.phases is None and analysis.fixed_estimates is False


def test_detection_on_synthetic_signals():
    time = np.arange(0, 30, 0.01)
    rng = np.random.default_rng(4)
    temperature = np.interp(time, [0, 10, 18, 25, 30], [22, 22, 40, 22, 22])
    phases = temperature_phases(time, temperature + 0.02 * rng.standard_normal(time.size))
    assert phases.heating_start_s == pytest.approx(10, abs=0.1)
    assert phases.heating_end_s == pytest.approx(18, abs=0.1)
    assert phases.cooling_end_s == pytest.approx(25, abs=0.1) and phases.cooling_end_reached
    exact = temperature_phases(time, temperature)
    assert (exact.heating_start_s, exact.heating_end_s, exact.cooling_end_s) == \
        pytest.approx((10, 18, 25), abs=1e-9)
    assert temperature_phases(time, np.full(time.size, 22.0)) is None
    assert temperature_phases(time, 22 + 0.02 * rng.standard_normal(time.size)) is None

    reference = np.where(time < 12, 1.0, 3.0)
    assert is_step_reference(reference) and not is_step_reference(np.sin(time))
    settled = settled_mask(time, reference, 1.0)
    assert not settled[(time >= 12) & (time < 12.99)].any()
    assert settled[(time >= 1.0) & (time < 12)].all() and settled[time >= 13.0].all()



def _image_links(text):
    return re.findall(r"!\[[^\]]*\]\(<?([^)>]+)>?\)", text)


def test_a_markdown_page_written_to_a_file_brings_its_figures(demo, tmp_path):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    page = tmp_path / "out" / "page.md"
    page.parent.mkdir()
    result = invoke("report", folder / "model.json", "--format", "md", "-o", page)
    assert_ok(result)
    links = _image_links(page.read_text())
    assert links and all(link.startswith("figures/") for link in links)
    assert all((page.parent / link).is_file() for link in links)  # every link resolves
    assert f"wrote {len(links)} figures into {page.parent / 'figures'}" in result.stderr
    # a folder of one's own, elsewhere: the links lead there from the page's folder
    elsewhere = tmp_path / "pictures of it"
    assert_ok(invoke("report", folder / "model.json", "--format", "md", "-o", page,
                     "--figures", elsewhere, "-q"))
    links = _image_links(page.read_text())
    assert links and all(link.startswith("../pictures of it/") for link in links)
    assert all((page.parent / link).is_file() for link in links)


def test_a_markdown_page_on_stdout_without_a_figures_folder_has_captions_only(demo, tmp_path,
                                                                               monkeypatch):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    monkeypatch.chdir(tmp_path)
    result = invoke("report", folder / "model.json", "--format", "md")
    assert_ok(result)
    assert _image_links(result.stdout) == []
    assert "**Figure 1.** " in result.stdout
    assert result.stderr.splitlines()[0] == (
        "Warning: a Markdown page on stdout shows its figures' captions only: the page is "
        "complete but for its figures; give --figures FOLDER to write the figures and link them")
    assert list(tmp_path.iterdir()) == []  # nothing written
    result = invoke("report", folder / "model.json", "--format", "md", "--figures", "figs", "-q")
    assert_ok(result)
    links = _image_links(result.stdout)
    assert links and all(link.startswith("figs/") and (tmp_path / link).is_file()
                         for link in links)


def test_a_json_report_names_the_figure_files_it_wrote_and_no_others(demo, tmp_path):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    page = tmp_path / "report.json"
    assert_ok(invoke("report", folder / "model.json", "--format", "json", "-o", page, "-q"))
    assert {figure["file"] for figure in json.loads(page.read_text())["figures"]} == {None}
    assert_ok(invoke("report", folder / "model.json", "--format", "json", "-o", page, "-q",
                     "--figures", tmp_path / "figs"))
    files = [figure["file"] for figure in json.loads(page.read_text())["figures"]]
    assert files and all(name.startswith("figs/") and (tmp_path / name).is_file()
                         for name in files)


# ---------------------------------------------------------------- each run's own actuator


def _volts_copy(folder, tmp_path):
    """The demo's model file with its input in V (another actuator, another SHA-256)."""
    document = json.loads((folder / "model.json").read_text())
    document["units"]["input"] = "V"
    path = tmp_path / "volts.json"
    path.write_text(json.dumps(document))
    return path


def _current_caption(page, run="run_steps"):
    return next(figure["caption"] for figure in page["figures"]
                if figure["key"] == f"current-{run}")


def _tracking_row(page, run="run_steps.csv"):
    table = next(table for table in page["tables"] if table["key"] == "tracking")
    return next(row for row in table["rows"] if row["run"] == run), table["caption"]


def test_a_run_is_judged_against_the_limits_of_its_own_model(demo, tmp_path):
    from msmatool.control.tracking import saturation_fraction
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    volts = _volts_copy(folder, tmp_path)
    result = invoke("report", volts, folder / "model.json", folder / "run_steps.csv",
                    "--format", "json", "-q")
    assert_ok(result)
    page = json.loads(result.stdout)
    # the run records its controller's limits (the demo's synthetic plant's +-2 A): those,
    # in its own model's units, not the first model's 0 / 3.6 V
    assert _current_caption(page).startswith(
        "Run run_steps.csv: commanded current i with the saturation limits -2 / 2 A (dashed; "
        "the limits the run recorded); ")
    table = read_output_csv(folder / "run_steps.csv")
    row, caption = _tracking_row(page)
    assert row["saturation_fraction"] == pytest.approx(
        saturation_fraction(table["input"].to_numpy(), (-2.0, 2.0)))
    assert "at -2 or 2 A." in caption
    # each model's inverse gets its own limits, its identified input range
    low, high = read_model(str(folder / "model.json")).fit.input_range
    inverse = next(figure["caption"] for figure in page["figures"]
                   if figure["key"] == "inverse-model")
    assert f"the limits are {low:g} / {high:g} A (dashed)" in inverse
    # a run that records no limits (an older msmatool's) is judged by its model's range
    older = tmp_path / "run_steps.csv"
    lines = (folder / "run_steps.csv").read_text().splitlines(keepends=True)
    older.write_text(lines[0].split(";")[0] + "\n" + "".join(lines[1:]))
    result = invoke("report", volts, folder / "model.json", older, "--format", "json", "-q")
    assert_ok(result)
    assert _current_caption(json.loads(result.stdout)).startswith(
        f"Run run_steps.csv: commanded current i with the saturation limits {low:g} / "
        f"{high:g} A (dashed; the identified input range of model.json, the run's model); ")


def test_a_run_whose_model_is_not_given_is_not_judged_against_other_limits(demo, tmp_path):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    run = folder / "run_steps.csv"
    recorded = run.read_text().splitlines()[0].split(": ")[1]
    without_limits = tmp_path / "run_steps.csv"  # as an older msmatool wrote it
    lines = run.read_text().splitlines(keepends=True)
    without_limits.write_text(lines[0].split(";")[0] + "\n" + "".join(lines[1:]))
    for inputs in ((run,), (_volts_copy(folder, tmp_path), run)):
        result = invoke("report", *inputs, "--format", "json", "-q")
        assert_ok(result)
        page = json.loads(result.stdout)
        reason = f"the run's model, SHA-256 {recorded[:12]}…, is not among the report's inputs"
        # the limits it recorded, never the other model's; no band without its model
        assert _current_caption(page).startswith(
            "Run run_steps.csv: commanded current i with the saturation limits -2 / 2 A "
            "(dashed; the limits the run recorded); ")
        steps = next(figure["caption"] for figure in page["figures"]
                     if figure["key"] == "steps-run_steps")
        assert f" No band is drawn: band unknown, give its model file ({reason})." in steps
        assert " band" not in steps.split(" No band is drawn")[0]  # no ±2 µm band of another
        result = invoke("report", *inputs[:-1], without_limits, "--format", "json", "-q")
        assert_ok(result)
        page = json.loads(result.stdout)
        assert _current_caption(page) == (
            f"Run run_steps.csv: commanded current i. Limits unknown: give its model file "
            f"({reason}); no saturation analysis for this run.")
        row, caption = _tracking_row(page)
        assert row["saturation_fraction"] is None
        assert "run_steps.csv: limits unknown, give its model file; – where unknown" in caption
    # a run CSV without its model_sha256 line
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(run.read_text().splitlines(keepends=True)[1:]))
    result = invoke("report", folder / "model.json", bare, "--format", "json", "-q")
    assert_ok(result)
    assert _current_caption(json.loads(result.stdout), "bare") == (
        "Run bare.csv: commanded current i. Limits unknown: give its model file (the run "
        "records no model SHA-256); no saturation analysis for this run.")


def test_limits_given_in_the_configuration_override_the_runs_own(demo, tmp_path):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    config = tmp_path / "limits.toml"
    config.write_text("[controller]\ninput_min = -1.5\ninput_max = 1.5\n")
    for inputs in ((folder / "model.json", folder / "run_steps.csv"),
                   (folder / "run_steps.csv",)):
        result = invoke("report", *inputs, "-c", config, "--format", "json", "-q")
        assert_ok(result)
        page = json.loads(result.stdout)
        # alone, the run's own header gives its units (input [A])
        assert _current_caption(page).startswith(
            "Run run_steps.csv: commanded current i with the saturation limits -1.5 / 1.5 "
            "A (dashed; the limits given); ")


def test_report_refuses_a_plant_in_other_units_than_a_model_as_simulate_does(demo, tmp_path):
    from tests.cli_helpers import assert_data_error, invoke

    folder, _ = demo
    volts = _volts_copy(folder, tmp_path)
    page = tmp_path / "page.html"
    expected = f"the plant (synthetic) has its input in A but the controller model {volts} in V"
    assert_data_error(invoke("report", volts, "--plant", "synthetic", "-o", page), expected)
    assert_data_error(invoke("simulate", "-m", volts, "--plant", "synthetic", "--duration",
                             "0.01", "-q"), expected)
    assert_data_error(invoke("report", folder / "model.json", "--plant", volts, "-o", page),
                      f"the plant ({volts}) has its input in V but the controller model "
                      f"{folder / 'model.json'} in A")
    assert not page.exists()


def test_report_refuses_a_log_in_other_units_than_its_model_as_predict_does(demo, tmp_path):
    from tests.cli_helpers import assert_data_error, invoke

    folder, _ = demo
    volts = _volts_copy(folder, tmp_path)
    log = demo_data_path("msma_openloop.csv")
    page = tmp_path / "page.md"
    expected = f"{log}: the input is in A but the model's input is in V"
    assert_data_error(invoke("report", volts, log, "--format", "md", "-o", page), expected)
    assert_data_error(invoke("predict", volts, log), expected)
    assert list(tmp_path.iterdir()) == [volts]  # no page, no figures


def test_a_markdown_page_named_as_its_figures_folder_is_refused_before_any_figure(
        demo, tmp_path, monkeypatch):
    from tests.cli_helpers import assert_data_error, invoke

    folder, _ = demo
    monkeypatch.chdir(tmp_path)
    assert_data_error(invoke("report", folder / "model.json", "--format", "md", "-o", "figures"),
                      "figures: is both the page and its figures' folder: give --figures "
                      "another folder")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "taken").mkdir()
    assert_data_error(invoke("report", folder / "model.json", "--format", "md", "-o", "taken"),
                      "taken: is a directory")
    assert list((tmp_path / "taken").iterdir()) == []


def test_a_hash_in_the_figures_folder_is_encoded_in_the_links():
    from msmatool.report.markdown import _link

    assert _link("run #2", "fit") == "<run %232/fit.png>"


def test_the_report_reads_the_demos_gzipped_runs(demo):
    # the demo writes run_*.csv.gz (issue 28: its folder was 80 MB of CSVs); the report of
    # a gzipped run is the report of its CSV, but for the name
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    assert sorted(path.name for path in folder.glob("run_*.csv.gz")) == sorted(
        f"{name}.csv.gz" for name in RUNS + ("run_sines_family", "run_sines_family_no_adapt"))
    pages = []
    for run in (folder / "run_steps.csv.gz", folder / "run_steps.csv"):
        result = invoke("report", folder / "model.json", run, "--format", "json", "-q")
        assert_ok(result)
        pages.append(result.stdout.replace("run_steps.csv.gz", "run_steps.csv"))
    assert pages[0] == pages[1]
    assert "Run run_steps.csv: commanded current i with the saturation limits -2 / 2 A" in \
        pages[0]
# ----------------------------------------------------------------------------- issue 28
def test_the_model_error_axis_spans_the_scored_samples_and_marks_the_warm_up():
    # a warm-up spike of -28 (the piezo log's) must not flatten the real error of +-0.3
    from msmatool.report import figures as draw

    time = np.arange(2000) / 200.0
    current = np.sin(2 * np.pi * time)
    predicted = 10 * current
    error = 0.3 * np.sin(2 * np.pi * 7 * time)
    error[:50] = np.linspace(-28.0, 0.0, 50)
    figure = draw.model_fit_figure(time, current, predicted + error, predicted, 1.0,
                                   {"input": "V", "output": "um"}, "t")
    axis = figure.axes[1]
    low, high = axis.get_ylim()
    assert -0.4 < low < -0.3 and 0.3 < high < 0.4
    legend = [text.get_text() for text in axis.get_legend().get_texts()]
    assert legend == ["warm-up (not in the metrics; leaves the axis)"]
    assert draw.scored_error_limits(error, 200) is not None
    calm = error.copy()
    calm[:200] = 0.0
    assert draw.scored_error_limits(calm, 200) is None  # nothing to clip: the usual axis


def test_a_model_on_another_log_names_it_and_gets_a_row(demo):
    from tests.cli_helpers import assert_ok, invoke

    folder, _ = demo
    other = demo_data_path("msma_validation.csv")
    result = invoke("report", folder / "model.json", other, "--format", "json")
    assert_ok(result)
    page = json.loads(result.stdout)
    caption = next(f["caption"] for f in page["figures"] if f["key"] == "fit-model")
    assert caption.startswith("Model model.json on msma_validation.csv (not its "
                              "identification log): ")
    (table,) = [t for t in page["tables"] if t["key"] == "identification"]
    rows = {row["data"]: row for row in table["rows"]}
    assert list(rows) == ["identification", "validation", "log: msma_validation.csv"]
    samples = int(re.search(r"On the (\d+) samples", caption).group(1))
    assert rows["log: msma_validation.csv"]["samples"] == samples
    assert "A row 'log: NAME' scores the model on the log" in table["caption"]
    # on its own identification log: said so, and no row (the fit block's is that one)
    result = invoke("report", folder / "model.json", demo_data_path("msma_openloop.csv"),
                    "--format", "json")
    assert_ok(result)
    page = json.loads(result.stdout)
    assert page["figures"][0]["caption"].startswith(
        "Model model.json on msma_openloop.csv (its identification log): ")
    assert [row["data"] for row in page["tables"][0]["rows"]] == ["identification",
                                                                  "validation"]


def test_a_fixed_family_run_is_the_fixed_compensator(demo):
    # its estimates follow the measured temperature: not constant, and still not adaptive
    from tests.cli_helpers import assert_ok, invoke

    folder, summary = demo
    names = ["run_sines_family", "run_sines_family_no_adapt", "run_sines_no_adapt"]
    first_lines = [gzip.open(summary.files[name], "rt").readline() for name in names]
    assert [line.rstrip().rsplit("; ", 1)[1] for line in first_lines] == [
        "adapt: true", "adapt: false", "adapt: false"]
    result = invoke("report", folder / "family.json",
                    *(summary.files[name] for name in names), "--format", "json")
    assert_ok(result)
    page = json.loads(result.stdout)
    tables = {table["key"]: table for table in page["tables"]}
    estimates = {row["run"]: row["estimates"] for row in tables["tracking"]["rows"]}
    assert estimates == {"run_sines_family.csv.gz": "adaptive",
                         "run_sines_family_no_adapt.csv.gz": "fixed",
                         "run_sines_no_adapt.csv.gz": "fixed"}
    # the family's adaptive run against the family's fixed one only (the single model's
    # fixed run has another controller model)
    pairs = {(row["adaptive_run"], row["fixed_run"]) for row in tables["adaptive_vs_fixed"]["rows"]}
    assert pairs == {("run_sines_family.csv.gz", "run_sines_family_no_adapt.csv.gz")}
    captions = {figure["key"]: figure["caption"] for figure in page["figures"]}
    fixed = captions["adaptation-run_sines_family_no_adapt"]
    assert fixed.startswith("Run run_sines_family_no_adapt.csv.gz: parameter estimates over time")
    assert "The fixed compensator (no adaptation): the estimates move only with the measured " \
        "temperature" in fixed
    assert captions["adaptation-run_sines_family"].startswith(
        "Run run_sines_family.csv.gz: parameter adaptation over time")
    assert "Every estimate is constant" in captions["adaptation-run_sines_no_adapt"]


def test_the_demo_s_own_report_labels_its_family_runs(demo):
    folder, summary = demo
    page = (folder / "report.html").read_text()

    def table(key):
        start = page.index(f'<table id="table-{key}">')
        body = page[start:page.index("</table>", start)]
        return [re.findall(r"<td[^>]*>(.*?)</td>", row) for row in
                re.findall(r"<tr><td.*?</tr>", body, re.S)]

    estimates = {row[0]: row[-1] for row in table("tracking")}
    assert estimates["run_sines_family_no_adapt.csv.gz"] == "fixed"
    assert estimates["run_sines_family.csv.gz"] == "adaptive"
    pairs = {(row[0], row[1]) for row in table("adaptive_vs_fixed")}
    assert pairs == {("run_sines.csv.gz", "run_sines_no_adapt.csv.gz"),
                     ("run_sines_family.csv.gz", "run_sines_family_no_adapt.csv.gz")}
    assert "Run run_sines_family_no_adapt.csv.gz: parameter estimates over time" in page


def test_the_demo_s_controllers_start_from_the_model_s_lambda(demo):
    # issue 28, item 9: the demo's runs start from the step log's lambda* in the model files
    folder, summary = demo
    expected = read_model(str(folder / "model.json")).extra["dynamics"]["lambda"]
    assert read_model(str(folder / "family.json")).extra["dynamics"]["lambda"] == expected
    for name in ("run_steps", "run_sines", "run_sines_family_no_adapt"):
        # the demo writes its runs with 12 significant digits
        assert read_output_csv(summary.files[name])["lambda_hat"].iloc[0] == float(
            f"{expected:.12g}"), name
