"""What a batch runs over: its items, from the command line's logs or models or a manifest CSV.

A manifest has a ``log`` column, an optional ``name`` column and any identify option as a
column, for per-log settings; a refused value is the item's ``problem`` (its row's error),
never the batch's.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

from msmatool.errors import DataError, MsmaError, UsageError
from msmatool.workflows.batch_summary import SUMMARY_NAME
from msmatool.workflows.identify import IdentifyOptions
from msmatool.workflows.settings import bandwidth_choice, number_list, number_or_auto

# ----------------------------------------------------------------------------- manifest
def _integer(text: str, setting: str, minimum: int = 0) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"'{text}' is not an integer", setting=setting) from None
    if value < minimum:
        raise UsageError(f"must be >= {minimum}, got {value}", setting=setting)
    return value


def _number(text: str, setting: str) -> float:
    value = number_or_auto(text, setting)
    if value == "auto":
        raise UsageError("must be a number, not auto", setting=setting)
    return value


def _boolean(text: str, setting: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "yes", "1"):
        return True
    if lowered in ("false", "no", "0"):
        return False
    raise UsageError(f"must be true or false, got '{text}'", setting=setting)


def _choice(*values: str):
    def parse(text: str, setting: str) -> str:
        if text.strip().lower() not in values:
            raise UsageError(f"must be one of {', '.join(values)}, got '{text}'",
                             setting=setting)
        return text.strip().lower()
    return parse


def _auto(text: str, setting: str) -> bool:
    if text.strip().lower() != "auto":
        raise UsageError(f"must be auto, got '{text}'", setting=setting)
    return True


def _text(text: str, setting: str) -> str:
    return text.strip()


#: manifest column -> (IdentifyOptions or LogOptions field, parser); the columns are
#: identify's option names with underscores
MANIFEST_OPTIONS = {
    "play_order": ("play_order", _integer),
    "deadzone_order": ("deadzone_order", _integer),
    "play_thresholds": ("play_thresholds", number_list),
    "deadzone_thresholds": ("deadzone_thresholds", number_list),
    "input_offset": ("input_offset", number_or_auto),
    "warmup": ("warmup_s", lambda text, setting: number_or_auto(text, setting, minimum=0.0)),
    "refine": ("refine", _boolean),
    "thresholds": ("threshold_method", _choice("uniform", "quantile", "optimize")),
    "loss": ("loss", _choice("l2", "huber")),
    "seed": ("seed", _integer),
    "qp_modeler": ("qp_modeler", _choice("clarabel", "cvxpy")),
    "bandwidth_per_s": ("bandwidth_per_s", bandwidth_choice),
    "orders": ("orders_auto", _auto),
    "max_play_order": ("max_play_order", _integer),
    "max_deadzone_order": ("max_deadzone_order", _integer),
    "validate": ("validate", _text),
    "split": ("split", _number),
}
MANIFEST_LOG_OPTIONS = {
    "input_column": ("input_column", _text),
    "output_column": ("output_column", _text),
    "time_column": ("time_column", _text),
    # their old names, as the options were called before (read as ever)
    "input": ("input_column", _text),
    "output": ("output_column", _text),
    "time": ("time_column", _text),
    "rate": ("rate_hz", _number),
    "nan": ("nan", _choice("error", "drop", "interpolate")),
    "resample": ("resample", _boolean),
    "input_unit": ("input_unit", _text),
    "output_unit": ("output_unit", _text),
    "time_unit": ("time_unit", _text),
}


#: the manifest columns of batch predict: the log's reading and the metrics' warm-up
PREDICT_COLUMNS = {"warmup", *MANIFEST_LOG_OPTIONS}


@dataclass(frozen=True)
class BatchItem:
    """One log of a batch: its name (the model file's stem), its path, its options.

    ``problem`` is the one-line reason it cannot run (a refused manifest value), if any.
    """

    name: str
    log: str
    options: IdentifyOptions
    problem: Optional[str] = None
    line: Optional[int] = None  # of its manifest, if it came from one


def batch_items(logs, manifest: Optional[str], options: IdentifyOptions,
                allowed: Optional[set] = None) -> list:
    """The items of a batch: the logs given (:func:`items_from_logs`) or a manifest's rows
    (:func:`items_from_manifest`, taking the option columns ``allowed``), not both.

    Raises
    ------
    UsageError
        Both, or several validation logs (a batch validates every log on one).
    """
    if isinstance(options.validate, tuple):
        raise UsageError("a batch validates every log on one log: give --validate once",
                         setting="validate")
    if manifest is not None and logs:
        raise UsageError("give the logs or --manifest, not both", setting="manifest")
    return (items_from_manifest(manifest, options, allowed) if manifest is not None
            else items_from_logs(logs or [], options))


def items_from_logs(logs, options: IdentifyOptions) -> list:
    """One item per log given on the command line, named by its file's stem."""
    if not logs:
        raise UsageError("give at least one log, or --manifest FILE.csv", setting="manifest")
    items = [BatchItem(_stem(log), log, options) for log in logs]
    _check_names(items, "two logs have the same file name '{name}'; give them names in a "
                        "--manifest (column name)", UsageError)
    return items


def items_from_models(models) -> list:
    """One item per model file (``batch simulate``), named by its file's stem."""
    items = [BatchItem(_stem(model), model, IdentifyOptions()) for model in models]
    _check_names(items, "two model files have the same file name '{name}'; rename one",
                 UsageError)
    return items


def items_from_manifest(path: str, options: IdentifyOptions,
                        allowed: Optional[set] = None) -> list:
    """One item per manifest row: the row's options over ``options`` (the command line's).

    ``allowed`` names the option columns this batch takes (None: every identify option;
    ``batch predict`` takes :data:`PREDICT_COLUMNS`).

    Raises
    ------
    DataError
        An unreadable manifest, no ``log`` column, an unknown column, duplicate names.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"{path}: no such manifest file" if not source.exists()
                        else f"{path}: is not a file")
    try:
        text = source.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read the manifest ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    columns = [name.strip() for name in (reader.fieldnames or [])]
    if "log" not in columns:
        raise DataError(f"{path}: the manifest has no 'log' column (found: "
                        f"{', '.join(columns) or 'nothing'})")
    known = {"log", "name", *(allowed if allowed is not None
                              else (*MANIFEST_OPTIONS, *MANIFEST_LOG_OPTIONS))}
    unknown = [name for name in columns if name not in known]
    if unknown:
        raise DataError(f"{path}: unknown manifest column '{unknown[0]}' (the columns are log, "
                        f"name and the options: {', '.join(sorted(known - {'log', 'name'}))})")
    if len(set(columns)) != len(columns):
        raise DataError(f"{path}: a manifest column appears twice")
    for old_name in ("input", "output", "time"):
        if old_name in columns and f"{old_name}_column" in columns:
            raise DataError(f"{path}: the columns {old_name} and {old_name}_column are one "
                            f"option ({old_name}_column is its new name): keep one")
    folder = source.parent
    items = []
    for number, raw in enumerate(reader, start=2):  # line 1 is the header
        if None in raw:  # cells beyond the header's: which column would they be?
            raise DataError(f"{path}: line {number} has more cells than the header has "
                            "columns")
        row = {key.strip(): (value or "").strip() for key, value in raw.items()}
        if not row.get("log"):
            raise DataError(f"{path}: line {number} has no log")
        log = str(folder / row["log"]) if not Path(row["log"]).is_absolute() else row["log"]
        name = row.get("name") or _stem(log)
        try:
            items.append(BatchItem(name, log, _row_options(row, options, folder),
                                   line=number))
        except MsmaError as exc:
            setting = getattr(exc, "setting", None)
            where = f"column {_column_of(setting)}: " if setting else ""
            items.append(BatchItem(name, log, options, line=number,
                                   problem=f"manifest line {number}: {where}{exc}"))
    if not items:
        raise DataError(f"{path}: the manifest lists no log")
    _check_names(items, f"{path}: the name '{{name}}' appears twice; model files are named "
                        "by it", DataError, where=f"{path}: ")
    return items


def _row_options(row: dict, options: IdentifyOptions, folder: Path) -> IdentifyOptions:
    given, log_given = {}, {}
    for column, (name, parse) in MANIFEST_OPTIONS.items():
        if row.get(column):
            given[name] = parse(row[column], name)
    for column, (name, parse) in MANIFEST_LOG_OPTIONS.items():
        if row.get(column):
            log_given[name] = parse(row[column], name)
    if "validate" in given and not Path(given["validate"]).is_absolute():
        given["validate"] = str(folder / given["validate"])
    return replace(options, **given, log=replace(options.log, **log_given))


def _column_of(setting: str) -> str:
    for table in (MANIFEST_OPTIONS, MANIFEST_LOG_OPTIONS):
        for column, (name, _parse) in table.items():
            if name == setting:
                return column
    return setting


def _stem(log: str) -> str:
    return Path(log).stem or Path(log).name


def _check_names(items, message: str, error: type, where: str = "") -> None:
    """Refuse names that cannot name a model file, and the same name twice (``error``, with
    ``message``: a usage error for logs given on the command line, a data error for a
    manifest's)."""
    seen = set()
    for item in items:
        bad = (not item.name or item.name in (".", "..") or "/" in item.name
               or "\\" in item.name)
        if bad:
            raise error(f"{where}'{item.name}' cannot name a result file (give a plain name)")
        if item.name == Path(SUMMARY_NAME).stem:
            raise error(f"{where}'{item.name}' cannot name a result file: {SUMMARY_NAME} is "
                        "the batch's own (rename the log, or give it a name in a --manifest)")
        if item.name in seen:
            raise error(message.format(name=item.name))
        seen.add(item.name)
