"""Property-based fuzz test of the CLI contract (issue 15, §5).

Hypothesis mutates valid inputs — lab logs, trajectories, step logs and run CSVs (small
truncations of the shipped demo data) and a model file (identified once per module with
``--play-order 2 --deadzone-order 1``, plus a dynamics block so that the model can be a plant)
— and feeds them to every command that reads them. For every example, through typer's
CliRunner:

- the exit code is 0, 1, 2 or 3, and no exception other than SystemExit escaped the command
  (no traceback);
- no raw numpy RuntimeWarning was raised, which a user would see on stderr (recorded, so the
  command runs as it would for the user; :data:`NOT_YET_FIXED` lists the sources still open);
- on failure stdout is empty, the fresh output folder holds nothing (no output file, no
  temporary file) and the last line of stderr is ``Error: ...`` of at most
  :data:`MAX_ERROR_CHARS` characters (exit 1, 3) or a usage panel (exit 2);
- on success the ``-o`` target exists, nothing else is left in the output folder, every
  JSON document written (``--json`` on stdout, a model file) is strict JSON and every CSV
  written has no ``nan`` or ``inf`` cell ("never print a non-finite metric as success");
- no input file changed, and no file appeared beside the inputs.

The default profile runs a few dozen examples per command (seeded, so CI is reproducible);
the ``heavy`` profile (``pytest -m heavy``, CI runs it too) runs many more with other seeds.
"""

from __future__ import annotations

import copy
import json
import math
import re
import signal
import tempfile
import traceback
import warnings
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from msmatool.workflows.demo import demo_data_path
from msmatool.formats.logs import split_name_unit

from .cli_helpers import flat, invoke

EXIT_CODES = {0, 1, 2, 3}
ROWS = 600              # rows of the small logs every mutation starts from
REPORT_ROWS = 1500      # the report needs samples after the model's 2.2 s warm-up
EXAMPLE_TIMEOUT_S = 20  # one example taking longer than this is a hang, not a slow run


# ----------------------------------------------------------------------------- profiles
def _settings(examples: int) -> settings:
    return settings(
        max_examples=examples, deadline=None, database=None, derandomize=False,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                               HealthCheck.function_scoped_fixture,
                               HealthCheck.filter_too_much],
        report_multiple_bugs=True, print_blob=False,
    )


# (examples per command in the default profile, in the heavy one): a report example renders
# figures (about 0.3 s), every other command takes a few tens of milliseconds
FAST_EXAMPLES, FAST_REPORT_EXAMPLES = 50, 10
HEAVY_EXAMPLES, HEAVY_REPORT_EXAMPLES = 250, 40


# ----------------------------------------------------------------------------- base inputs
def _head(name: str, rows: int, start: int = 0) -> bytes:
    lines = demo_data_path(name).read_bytes().splitlines(keepends=True)
    return b"".join(lines[:1] + lines[1 + start:1 + start + rows])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict:
    """The valid inputs every example mutates, by role: bytes of each file."""
    folder = tmp_path_factory.mktemp("fuzz-base")
    files = {
        "log": _head("msma_openloop.csv", ROWS),
        "long_log": _head("msma_openloop.csv", REPORT_ROWS),
        "traj": _head("desired_trajectory.csv", ROWS),
        "steps": _head("msma_steps.csv", ROWS, start=1700),  # a current step at row 2000
    }
    for role, content in files.items():
        (folder / f"{role}.csv").write_bytes(content)
    static = folder / "static.json"
    _check_ok(invoke("identify", demo_data_path("msma_openloop.csv"), "--play-order", "2",
                     "--deadzone-order", "1", "-o", static, "-q"))
    model = folder / "model.json"
    _check_ok(invoke("dynamics", folder / "steps.csv", "-m", static, "-o", model, "-q"))
    run = folder / "run.csv"
    _check_ok(invoke("simulate", "-m", model, "--duration", "0.2", "-o", run, "-q"))
    files["model"] = model.read_bytes()
    files["run"] = run.read_bytes()
    return files


def _check_ok(result):
    assert result.exit_code == 0, (result.exit_code, result.stderr, _traceback(result))


# ----------------------------------------------------------------------------- CSV mutations
CELL_VALUES = [
    "", " ", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e309",
    "1e-300", "-1e-300", "5e-324", "0", "-0", "1e400", "abc", "1,5", "1.2.3", "0x10", "--1",
    "+", "e5", "1e", "true", "None", "null", "NA", "N/A", "#", '"1"', "'1'", "١٢", "½",
    "9" * 400, "1" + "0" * 320, "\t", "µm",
]
HEADER_NAMES = [
    "", "time", "current", "displacement", "time [s]", "current [A]", "displacement [um]",
    "current [mA]", "displacement [m]", "displacement [µm]", "TIME [S]", "x", "desired",
    "reference", "position", "input", "0", "current [A] [V]", "displacement [", "Strom [Å]",
]
SCALES = [0.0, -1.0, 1e-300, 1e-320, 1e300, 1e307, 1e308, 1e-9, 1e9]
EXTREMES = [1e308, -1e308, 1.7976931348623157e308, 1e300, 1e-300, -1e-300, 5e-324, 1e15,
            -1e15, 1e-15, float("nan"), float("inf"), float("-inf")]
DELIMITERS = [";", "\t", " ", "|", ", ", "  "]
NEWLINES = ["\r\n", "\r", "\n\n"]


@dataclass
class Table:
    rows: list            # list of lists of cells (str), the header first
    delimiter: str = ","
    newline: str = "\n"
    preamble: list = field(default_factory=list)  # the "#" lines before the header

    @classmethod
    def parse(cls, content: bytes) -> "Table":
        lines = content.decode("utf-8").splitlines()
        preamble = []
        while lines and lines[0].startswith("#"):  # a run CSV's "# model_sha256: ..."
            preamble.append(lines.pop(0))
        return cls([line.split(",") for line in lines], preamble=preamble)

    def render(self) -> bytes:
        lines = self.preamble + [self.delimiter.join(row) for row in self.rows]
        return (self.newline.join(lines) + self.newline).encode("utf-8")

    @property
    def width(self) -> int:
        return max((len(row) for row in self.rows), default=1) or 1


def _row(draw, table, data_only=True) -> int:
    low = 1 if data_only and len(table.rows) > 1 else 0
    return draw(st.integers(low, max(len(table.rows) - 1, low)))


def _column(draw, table) -> int:
    return draw(st.integers(0, table.width - 1))


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return None


def _cell(draw) -> str:
    # no random float between 1e4 and 1e9: as a time stamp under --resample it would make a
    # grid of 1e7..1e11 samples, gigabytes, a memory exhaustion rather than a failure
    # (op_time_gap gives the gaps that fail at once)
    return draw(st.one_of(
        st.sampled_from(CELL_VALUES),
        st.floats(allow_nan=True, allow_infinity=True)
        .filter(lambda v: not 1e4 <= abs(v) <= 1e9).map(repr),
        st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6),
    ))


def op_drop_rows(draw, t):
    if t.rows:
        i = _row(draw, t, data_only=False)
        del t.rows[i:i + draw(st.sampled_from([1, 2, 10, 300]))]


def op_duplicate_rows(draw, t):
    if t.rows:
        i = _row(draw, t)
        t.rows[i:i] = [list(r) for r in t.rows[i:i + draw(st.sampled_from([1, 5]))]]


def op_swap_rows(draw, t):
    if len(t.rows) > 1:
        i, j = _row(draw, t, data_only=False), _row(draw, t)
        t.rows[i], t.rows[j] = t.rows[j], t.rows[i]


def op_truncate_rows(draw, t):
    del t.rows[draw(st.sampled_from([1, 2, 3, 5, 12, 50, 150])):]


def op_corrupt_cell(draw, t):
    if t.rows:
        row = t.rows[_row(draw, t)]
        j = _column(draw, t)
        if j < len(row):
            row[j] = _cell(draw)


def op_corrupt_column(draw, t):
    j, every, value = _column(draw, t), draw(st.sampled_from([1, 2, 7, 50])), _cell(draw)
    for row in t.rows[1::every]:
        if j < len(row):
            row[j] = value


def op_scale_column(draw, t):
    j, factor = _column(draw, t), draw(st.sampled_from(SCALES))
    for row in t.rows[1:]:
        if j < len(row) and _number(row[j]) is not None:
            row[j] = repr(_number(row[j]) * factor)


def op_spike(draw, t):
    if len(t.rows) > 1:
        row = t.rows[_row(draw, t)]
        j = draw(st.integers(0, t.width - 1))
        if j < len(row):
            row[j] = repr(draw(st.sampled_from(EXTREMES)))


def op_scale_values(draw, t):
    factor = draw(st.sampled_from(SCALES))
    for row in t.rows[1:]:
        for j in range(1, len(row)):
            if _number(row[j]) is not None:
                row[j] = repr(_number(row[j]) * factor)


def op_shift_column(draw, t):
    j, shift = _column(draw, t), draw(st.sampled_from([1e12, -1e12, 1e300, 1e-300]))
    for row in t.rows[1:]:
        if j < len(row) and _number(row[j]) is not None:
            row[j] = repr(_number(row[j]) + shift)


def op_constant_column(draw, t):
    j, value = _column(draw, t), draw(st.sampled_from(["0", "1", "1e308", "-5"]))
    for row in t.rows[1:]:
        if j < len(row):
            row[j] = value


def op_add_column(draw, t):
    name = draw(st.sampled_from(HEADER_NAMES))
    source = _column(draw, t)
    for k, row in enumerate(t.rows):
        row.append(name if k == 0 else (row[source] if source < len(row) else ""))


def op_drop_column(draw, t):
    j = _column(draw, t)
    for row in t.rows:
        if j < len(row):
            del row[j]


def op_ragged_row(draw, t):
    if t.rows:
        row = t.rows[_row(draw, t, data_only=False)]
        if draw(st.booleans()) and row:
            row.pop()
        else:
            row.append(_cell(draw))


def op_rename_header(draw, t):
    if t.rows:
        j = _column(draw, t)
        if j < len(t.rows[0]):
            t.rows[0][j] = draw(st.sampled_from(HEADER_NAMES))


def op_drop_header(draw, t):
    if t.rows:
        del t.rows[0]


def op_duplicate_timestamp(draw, t):
    if len(t.rows) > 2:
        i = draw(st.integers(2, len(t.rows) - 1))
        if t.rows[i] and t.rows[i - 1]:
            t.rows[i][0] = t.rows[i - 1][0]


def op_swap_timestamps(draw, t):
    if len(t.rows) > 2:
        i, j = _row(draw, t), _row(draw, t)
        if t.rows[i] and t.rows[j]:
            t.rows[i][0], t.rows[j][0] = t.rows[j][0], t.rows[i][0]


def op_jitter_timestamp(draw, t):
    if len(t.rows) > 2:
        i = _row(draw, t)
        value = _number(t.rows[i][0]) if t.rows[i] else None
        if value is not None:
            t.rows[i][0] = repr(value + draw(st.sampled_from([1e-4, -1e-4, 3e-3, 1e-12])))


def op_time_gap(draw, t):
    """One time stamp far from the others: a gap that --resample (or simulate --reference)
    would fill; values from 1e4 to 1e9 s are left out: they take gigabytes before failing."""
    if len(t.rows) > 2 and t.rows[-1]:
        row = draw(st.sampled_from([t.rows[-1], t.rows[1], t.rows[len(t.rows) // 2]]))
        if row:
            row[0] = draw(st.sampled_from(["50", "1e10", "1e300", "1e308", "-1e308", "-50"]))


def op_reverse_block(draw, t):
    i = _row(draw, t)
    k = draw(st.sampled_from([2, 10, 600]))
    t.rows[i:i + k] = t.rows[i:i + k][::-1]


def op_scale_time(draw, t):
    # (not 1e5..1e7: simulate --reference would fill gigabytes before refusing the run)
    factor = draw(st.sampled_from([1e-9, 1e-300, 1e2, 1e9, 1e300, -1.0, 0.0]))
    for row in t.rows[1:]:
        if row and _number(row[0]) is not None:
            row[0] = repr(_number(row[0]) * factor)


def op_blank_and_comment_lines(draw, t):
    i = _row(draw, t, data_only=False)
    t.rows.insert(i, [draw(st.sampled_from(["", "# a comment", "   ", "\x00", "end"]))])


def op_pad_and_quote(draw, t):
    fmt = draw(st.sampled_from([" {} ", '"{}"', "{} ", "'{}'", "{}\t"]))
    j = _column(draw, t)
    for row in t.rows[1:]:
        if j < len(row):
            row[j] = fmt.format(row[j])


def op_model_line(draw, t):
    """The run CSV's "# model_sha256:" line dropped, set to another model's or to no SHA-256,
    or moved below the header (where it is an ordinary comment)."""
    line = draw(st.sampled_from([None, "# model_sha256: " + "0" * 64, "# model_sha256: xyz",
                                 "# model_sha256:", "#model_sha256:" + "A" * 64, "moved"]))
    if line == "moved":
        t.rows[1:1] = [[text] for text in t.preamble]
        t.preamble = []
    else:
        t.preamble = [] if line is None else [line]


def op_delimiter(draw, t):
    t.delimiter = draw(st.sampled_from(DELIMITERS))


def op_newline(draw, t):
    t.newline = draw(st.sampled_from(NEWLINES))


TABLE_OPS = [
    op_corrupt_cell, op_drop_rows, op_duplicate_rows, op_swap_rows, op_truncate_rows,
    op_spike, op_scale_values, op_corrupt_column, op_scale_column, op_shift_column,
    op_constant_column, op_add_column,
    op_drop_column, op_ragged_row, op_rename_header, op_drop_header, op_duplicate_timestamp,
    op_swap_timestamps, op_jitter_timestamp, op_time_gap, op_reverse_block, op_scale_time,
    op_blank_and_comment_lines, op_pad_and_quote, op_delimiter, op_newline, op_model_line,
    # twice as likely: the mutations that keep the file readable and reach the numerics
    op_spike, op_scale_values, op_scale_column, op_time_gap,
]

INVALID_BYTES = [b"\xff", b"\xfe\xff", b"\xc3\x28", b"\xe9", b"\x00", b"\x80abc", b"\xed\xa0\x80"]


def bop_bom(draw, content):
    return b"\xef\xbb\xbf" + content


def bop_utf16(draw, content):
    return content.decode("utf-8", "replace").encode(
        draw(st.sampled_from(["utf-16", "utf-16-le"])))


def bop_latin1(draw, content):
    return content.decode("utf-8", "replace").replace("[um]", "[µm]").encode("latin-1", "replace")


def bop_invalid_bytes(draw, content):
    at = draw(st.integers(0, len(content)))
    return content[:at] + draw(st.sampled_from(INVALID_BYTES)) + content[at:]


def bop_truncate(draw, content):
    return content[:draw(st.integers(min(len(content), 30), len(content)))]


def bop_garbage_tail(draw, content):
    return content + draw(st.one_of(st.sampled_from([b"\x1a", b"\x00" * 8, b"1,2", b"\n\n\n"]),
                                    st.binary(max_size=16)))


def bop_replace(draw, content):
    return draw(st.sampled_from([b"", b"\n", b"   \n", b"\xef\xbb\xbf", b"time,current\n",
                                 b"PK\x03\x04" + content[:64], b"\x89HDF\r\n\x1a\n"]))


BYTE_OPS = [bop_truncate, bop_bom, bop_invalid_bytes, bop_utf16, bop_latin1,
            bop_garbage_tail, bop_replace]


@dataclass(frozen=True)
class Source:
    """A valid input file that the strategies mutate (with a short repr for hypothesis'
    reports)."""

    role: str
    content: bytes

    def __repr__(self) -> str:
        return f"<the valid {self.role} file, {len(self.content)} bytes>"


@st.composite
def mutated_csv(draw, source: Source) -> bytes:
    """The bytes of a CSV after up to three table mutations and up to two byte mutations."""
    table = Table.parse(source.content)
    for op in draw(st.lists(st.sampled_from(TABLE_OPS), min_size=1, max_size=3)):
        op(draw, table)
    result = table.render()
    if draw(st.integers(0, 2)) == 0:  # one example in three also gets its bytes mangled
        for op in draw(st.lists(st.sampled_from(BYTE_OPS), min_size=1, max_size=2)):
            result = op(draw, result)
    return result


# ----------------------------------------------------------------------------- model mutations
DEEP = "__fuzz_deep_{}__"    # a placeholder, replaced by a nested list in the JSON text
FORWARD = ("play", "deadzone", "offset", "input_offset")
NUMBERS = [
    1e308, -1e308, 1.7976931348623157e308, 1e-300, -1e-300, 5e-324, 0.0, -0.0, -1.0, 1e15,
    -1e15, 2**63, -(2**63), 10**400, float("nan"), float("inf"), float("-inf"),
]
OTHER_VALUES = [None, True, False, "1.0", "NaN", "", "A", [], {}, [1, 2], {"a": 1}, [None],
                ["1"], [[1.0]]]


def _json_paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for key in value:
            yield from _json_paths(value[key], prefix + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _json_paths(item, prefix + (index,))


def _get(doc, path):
    for key in path:
        doc = doc[key]
    return doc


def _weird(draw):
    """A value of another type or out of range (a fresh copy: later mutations change it)."""
    return copy.deepcopy(draw(st.one_of(
        st.sampled_from(NUMBERS), st.sampled_from(OTHER_VALUES),
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([DEEP.format(n) for n in (2, 60, 1000, 100_000)]),
    )))


def _set(doc, path, value):
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _delete(doc, path):
    if not path:
        return {}
    parent = _get(doc, path[:-1])
    del parent[path[-1]]
    return doc


def _rebuilt_inverse(doc):
    """The document with the inverse recomputed from its (mutated) forward parameters, so that
    the reader's inverse check lets the forward values through; without the inverse block when
    that cannot be done."""
    from msmatool.formats.modelfile import model_from_dict

    forward = {k: v for k, v in doc.items() if k != "inverse"}
    try:
        return model_from_dict(json.loads(json.dumps(forward))).to_dict()
    except Exception:  # the package refuses it: the CLI must refuse it too
        return forward


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _scaled(value, factor):
    try:
        return value * factor
    except OverflowError:  # an integer beyond float: keep it
        return value


def _in_blocks(doc, paths, blocks, test):
    return [p for p in paths if p and p[0] in blocks and test(_get(doc, p))]


# the blocks whose numbers a run uses: the forward parameters, then what plants, scenarios
# and reports read from the fit and dynamics blocks
VALUE_BLOCKS = FORWARD + ("fit", "dynamics")


def mm_forward(draw, doc, paths, path):
    """One forward parameter set to an extreme, the inverse recomputed to match."""
    numbers = _in_blocks(doc, paths, FORWARD, _numeric)
    if numbers:
        doc = _set(doc, draw(st.sampled_from(numbers)), draw(st.sampled_from(NUMBERS)))
        doc = _rebuilt_inverse(doc)
    return doc


def mm_scale_list(draw, doc, paths, path):
    """A list of numbers (weights, thresholds, ranges) scaled, the inverse recomputed."""
    lists = _in_blocks(doc, paths, VALUE_BLOCKS,
                       lambda v: isinstance(v, list) and v and all(map(_numeric, v)))
    if lists:
        where = draw(st.sampled_from(lists))
        factor = draw(st.sampled_from(SCALES + [1e-12, 1e12]))
        doc = _rebuilt_inverse(_set(doc, where, [_scaled(v, factor) for v in _get(doc, where)]))
    return doc


def mm_value(draw, doc, paths, path):
    """A number of the fit or dynamics block (ranges, noise, warm-up, lambda*) set to an
    extreme or another type."""
    numbers = _in_blocks(doc, paths, ("fit", "dynamics", "offset", "input_offset"), _numeric)
    if numbers:
        doc = _set(doc, draw(st.sampled_from(numbers)), _weird(draw))
    return doc


def mm_set(draw, doc, paths, path):
    return _set(doc, path, _weird(draw))


def mm_delete(draw, doc, paths, path):
    return _delete(doc, path)


def mm_scale(draw, doc, paths, path):
    target = _get(doc, path)
    if _numeric(target):
        doc = _set(doc, path, _scaled(target, draw(st.sampled_from(SCALES + [1e-12, 1e12]))))
    return doc


def mm_wrap(draw, doc, paths, path):
    target = _get(doc, path)
    for _ in range(draw(st.sampled_from([1, 3, 50]))):
        target = [target]
    return _set(doc, path, target)


def mm_rename(draw, doc, paths, path):
    if path and isinstance(path[-1], str):
        parent = _get(doc, path[:-1])
        new = draw(st.sampled_from([path[-1].upper(), path[-1] + " ", "x"]))
        parent[new] = parent.pop(path[-1])
    return doc


def mm_resize(draw, doc, paths, path):
    lists = [p for p in paths if isinstance(_get(doc, p), list)]
    if lists:
        target = _get(doc, draw(st.sampled_from(lists)))
        if target and draw(st.booleans()):
            target.pop(draw(st.integers(0, len(target) - 1)))
        else:
            target.append(draw(st.sampled_from([0.0, 1.0, target[-1] if target else 1.0])))
    return doc


def mm_drop_inverse(draw, doc, paths, path):
    if isinstance(doc, dict):
        doc.pop("inverse", None)
    return doc


def mm_extra_key(draw, doc, paths, path):
    target = _get(doc, path)
    if isinstance(target, dict):
        target[draw(st.sampled_from(["x", "", "schema", "__proto__"]))] = _weird(draw)
    return doc


def mm_top(draw, doc, paths, path):
    return copy.deepcopy(draw(st.sampled_from([[], 1, "model", None, [doc],
                                               DEEP.format(100_000)])))


MODEL_OPS = [mm_forward, mm_scale_list, mm_value, mm_set, mm_delete, mm_scale, mm_wrap,
             mm_rename, mm_resize, mm_drop_inverse, mm_extra_key, mm_top,
             # three times as likely: the mutations that pass the reader and reach the numerics
             mm_forward, mm_scale_list, mm_value, mm_forward, mm_scale_list, mm_value]


@st.composite
def mutated_model(draw, source: Source) -> bytes:
    """The bytes of a model file after one to three structural mutations and, one time in
    four, a text mutation."""
    doc = json.loads(source.content)
    for op in draw(st.lists(st.sampled_from(MODEL_OPS), min_size=1, max_size=3)):
        if not isinstance(doc, (dict, list)):
            break
        paths = list(_json_paths(doc))
        core = [p for p in paths if p and p[0] != "provenance"] or paths
        path = draw(st.sampled_from(core) if draw(st.integers(0, 4)) else st.sampled_from(paths))
        doc = op(draw, doc, paths, path)
    text = json.dumps(doc, indent=2, allow_nan=True)
    for depth in (2, 60, 1000, 100_000):
        text = text.replace(f'"{DEEP.format(depth)}"', "[" * depth + "1" + "]" * depth)
    result = text.encode("utf-8")
    if draw(st.integers(0, 3)) == 0:
        result = draw(st.sampled_from(MODEL_TEXT_OPS))(draw, result)
    return result


def mop_duplicate_key(draw, content):
    key = draw(st.sampled_from([b'"offset": "x", ', b'"schema": 1, ', b'"play": null, ']))
    return content.replace(b"{", b"{" + key, 1)


def mop_trailing(draw, content):
    return content + draw(st.sampled_from([b",", b"}", b"\x00", b"garbage", b"\n" * 3]))


MODEL_TEXT_OPS = [bop_truncate, bop_bom, bop_invalid_bytes, bop_utf16, bop_replace,
                  mop_duplicate_key, mop_trailing]


# ----------------------------------------------------------------------------- commands
@dataclass(frozen=True)
class Case:
    """One command: its arguments given the input paths and the output target, the input
    the examples mutate and how, and option sets drawn per example."""

    name: str
    fuzzed: str                         # the role of the mutated input
    argv: Callable[[dict, Path], list]  # (paths by role, output target) -> arguments
    output: str                         # the -o target's name in the output folder
    options: tuple = ((),)
    stdin: bool = False                 # the fuzzed input may come through "-"
    examples: tuple = (FAST_EXAMPLES, HEAVY_EXAMPLES)
    written: tuple = field(default=())  # files the -o target is a folder of


REPORT_EXAMPLES = (FAST_REPORT_EXAMPLES, HEAVY_REPORT_EXAMPLES)
REPORT_OPTIONS = (("--format", "md"), ("--format", "json"), ("--format", "html"))


def _report(p, out):
    return ["report", p["model"], p["long_log"], "-o", out]


LOG_CASES = [
    Case("identify", "log", lambda p, out: ["identify", p["log"], "-o", out], "model.json",
         options=((), ("--json",), ("--nan", "interpolate", "--resample"), ("--nan", "drop"),
                  ("--no-refine", "--json"), ("--play-order", "2", "--deadzone-order", "1"),
                  ("--thresholds", "quantile", "--loss", "huber")),
         stdin=True),
    Case("predict", "log", lambda p, out: ["predict", p["model"], p["log"], "-o", out],
         "prediction.csv",
         options=((), ("--json",), ("--nan", "drop", "--json"), ("--resample",),
                  ("--nan", "interpolate", "--resample", "--json")),
         stdin=True),
    Case("compensate", "traj", lambda p, out: ["compensate", p["model"], p["traj"], "-o", out],
         "current.csv",
         options=((), ("--check",), ("--nan", "interpolate"), ("--resample", "--check")),
         stdin=True),
    Case("dynamics", "steps", lambda p, out: ["dynamics", p["steps"], "-m", p["model"], "-o", out],
         "model2.json", options=((), ("--json",), ("--nan", "drop", "--resample", "--json")),
         stdin=True),
    Case("replay", "run", lambda p, out: ["replay", p["run"], "-m", p["model"], "-o", out],
         "replay.csv", options=((), ("--json",), ("--no-adapt",), ("--closed-loop", "--json")),
         stdin=True),
    Case("simulate", "run",
         lambda p, out: ["simulate", "-m", p["model"], "--reference", p["run"], "-o", out],
         "run.csv", options=((), ("--json",), ("--plant", "synthetic", "--json"))),
    Case("report", "long_log", _report, "report.out", options=REPORT_OPTIONS,
         examples=REPORT_EXAMPLES),
    Case("report", "run", lambda p, out: [*_report(p, out), p["run"]], "report.out",
         options=REPORT_OPTIONS[:2], examples=REPORT_EXAMPLES),
]

MODEL_CASES = [
    Case("predict", "model", lambda p, out: ["predict", p["model"], p["log"], "-o", out],
         "prediction.csv", options=((), ("--json",))),
    Case("compensate", "model", lambda p, out: ["compensate", p["model"], p["traj"], "-o", out],
         "current.csv", options=((), ("--check",))),
    Case("dynamics", "model",
         lambda p, out: ["dynamics", p["steps"], "-m", p["model"], "-o", out], "model2.json",
         options=((), ("--json",))),
    Case("simulate", "model",
         lambda p, out: ["simulate", "-m", p["model"], "--duration", "0.2", "-o", out],
         "run.csv",
         options=(("--plant", "synthetic"), ("--plant", "synthetic", "--json"),
                  ("--plant", "synthetic", "--no-adapt"), (), ("--json",))),
    Case("replay", "model", lambda p, out: ["replay", p["run"], "-m", p["model"], "-o", out],
         "replay.csv", options=((), ("--json",), ("--closed-loop",))),
    Case("export-c", "model", lambda p, out: ["export-c", p["model"], "-o", out], "c",
         written=("msma_model.c", "msma_model.h")),
    Case("report", "model", _report, "report.out", options=REPORT_OPTIONS,
         examples=REPORT_EXAMPLES),
]


# ----------------------------------------------------------------------------- the contract
class ExampleTimeout(BaseException):
    """Raised by the alarm in a hung example: a BaseException, so neither the package nor the
    CliRunner swallows it."""


@contextmanager
def _time_limit(seconds: float, what: str):
    def alarm(signum, frame):
        raise ExampleTimeout(f"{what} took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _traceback(result) -> str:
    """The escaped exception's traceback, without the frames of typer and the test."""
    if result.exc_info is None or isinstance(result.exception, SystemExit):
        return ""
    frames = [frame for frame in traceback.extract_tb(result.exc_info[2])
              if "site-packages" not in frame.filename and "testing.py" not in frame.filename]
    return ("Traceback (most recent call last):\n"
            + "".join(traceback.format_list(frames))
            + "".join(traceback.format_exception_only(result.exc_info[0], result.exc_info[1])))


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None
            for p in sorted(folder.rglob("*"))}


def _strict_json(text: str, what: str):
    def refuse(constant):
        raise AssertionError(f"{what}: non-finite number {constant} in JSON")

    try:
        return json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as exc:
        raise AssertionError(f"{what} is not JSON ({exc}): {text[:300]!r}") from None


def check_contract(case: Case, files: dict, options: tuple, via_stdin: bool):
    """Run one command on the given input files and assert the CLI contract."""
    with tempfile.TemporaryDirectory(prefix="msmatool-fuzz-") as scratch:
        inputs, out = Path(scratch) / "in", Path(scratch) / "out"
        inputs.mkdir()
        out.mkdir()
        paths = {}
        for role, content in files.items():
            path = inputs / (f"{role}.json" if role == "model" else f"{role}.csv")
            path.write_bytes(content)
            paths[role] = str(path)
        stdin = None
        if via_stdin:
            stdin, paths[case.fuzzed] = files[case.fuzzed], "-"
        target = out / case.output
        args = [*case.argv(paths, target), *options]
        before = _snapshot(inputs)
        # recorded, not raised: the command runs as it would for a user, who would see each
        # of these on stderr
        with _time_limit(EXAMPLE_TIMEOUT_S, " ".join(map(str, args))), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = invoke(*args, input=stdin)
        raw = [f"{Path(w.filename).name}:{w.lineno}: {w.category.__name__}: {w.message}"
               for w in caught if issubclass(w.category, RuntimeWarning)
               and not _not_yet_fixed(w.filename)]
        context = (f"\ncommand: msmatool {' '.join(map(str, args))}"
                   f"{' < ' + case.fuzzed if via_stdin else ''}\nexit code: {result.exit_code}"
                   f"\nstdout: {result.stdout[:500]!r}\nstderr: {result.stderr[-1500:]!r}"
                   f"\nwarnings: {raw}\n{_traceback(result)}")
        left = sorted(str(p.relative_to(out)) for p in out.rglob("*"))

        assert result.exit_code in EXIT_CODES, context
        assert result.exception is None or isinstance(result.exception, SystemExit), context
        assert "Traceback" not in result.stderr, context
        assert not raw, "a raw numpy warning would reach stderr" + context
        assert _snapshot(inputs) == before, "an input file changed or appeared" + context
        if result.exit_code == 0:
            expected = {case.output} | {f"{case.output}/{name}" for name in case.written}
            if ("--format", "md") in zip(options, options[1:]):  # the page brings its figures
                expected |= {name for name in left if name == "figures"
                             or name.startswith("figures/") and name.endswith(".png")}
            assert target.exists(), "exit 0 without the -o target" + context
            assert set(left) == expected, f"left in the output folder: {left}" + context
            if "--json" in options:
                _strict_json(result.stdout, "--json stdout" + context)
            if case.output.endswith(".json"):
                _strict_json(target.read_text(encoding="utf-8"), "the model written" + context)
            if case.output.endswith(".csv"):
                _finite_csv(target.read_text(encoding="utf-8"), "the CSV written" + context)
            return
        assert result.stdout == "", "stdout on failure" + context
        assert left == [], f"left in the output folder on failure: {left}" + context
        lines = result.stderr.strip().splitlines()
        if result.exit_code == 2:
            assert "Usage:" in flat(result.stderr), context
        else:
            assert lines and lines[-1].startswith("Error:"), context
            assert len(lines[-1]) <= MAX_ERROR_CHARS, "an error line too long to read" + context


#: an "Error:" line longer than this is not one readable line (a 300-digit count was)
MAX_ERROR_CHARS = 600
_NON_FINITE_CELL = re.compile(r"(?:^|,)[ \t]*[+-]?(?:nan|inf|infinity)[ \t]*(?=,|$)",
                              re.IGNORECASE | re.MULTILINE)
#: sources of raw numpy warnings that issue 15 has not fixed yet (not this test's to fix)
NOT_YET_FIXED = ()  # none open now


def _not_yet_fixed(filename: str) -> bool:
    return any(part in filename.replace("\\", "/") for part in NOT_YET_FIXED)


def _finite_csv(text: str, what: str):
    """Every cell of a CSV written on success is a finite number ("never print a non-finite
    value as success")."""
    found = _NON_FINITE_CELL.search(text)
    if found:
        line = text.count("\n", 0, found.start()) + 1
        raise AssertionError(f"{what}: a non-finite cell at line {line}: "
                             f"{text.splitlines()[line - 1][:200]!r}")


def _fuzz(case: Case, base: dict, heavy: bool):
    """The hypothesis test of one command, seeded by its name and profile."""
    examples = case.examples[1 if heavy else 0]
    strategy = mutated_model if case.fuzzed == "model" else mutated_csv
    extension = 1 if heavy else 0

    @seed(zlib.crc32(f"{case.name}/{case.fuzzed}/{extension}".encode()))
    @settings(_settings(examples))
    @given(data=st.data())
    def run(data):
        files = dict(base)
        files[case.fuzzed] = data.draw(strategy(Source(case.fuzzed, base[case.fuzzed])),
                                       label=case.fuzzed)
        options = data.draw(st.sampled_from(case.options), label="options")
        via_stdin = case.stdin and data.draw(st.booleans(), label="stdin")
        check_contract(case, files, options, via_stdin)

    run()


def _id(case: Case) -> str:
    return f"{case.name}-{case.fuzzed}"


# ----------------------------------------------------------------------------- tests
@pytest.mark.parametrize("case", LOG_CASES + MODEL_CASES, ids=_id)
def test_valid_inputs_pass(base, case):
    """The unmutated inputs succeed with every option set, so the fuzz starts from valid
    inputs (and the contract's success branch is exercised)."""
    for options in case.options:
        check_contract(case, base, options, via_stdin=False)


@pytest.mark.parametrize("case", LOG_CASES, ids=_id)
def test_mutated_logs(base, case):
    _fuzz(case, base, heavy=False)


@pytest.mark.parametrize("case", MODEL_CASES, ids=_id)
def test_mutated_models(base, case):
    _fuzz(case, base, heavy=False)


@pytest.mark.heavy
@pytest.mark.parametrize("case", LOG_CASES, ids=_id)
def test_mutated_logs_heavy(base, case):
    _fuzz(case, base, heavy=True)


@pytest.mark.heavy
@pytest.mark.parametrize("case", MODEL_CASES, ids=_id)
def test_mutated_models_heavy(base, case):
    _fuzz(case, base, heavy=True)


# ----------------------------------------------------------------------------- found by fuzzing
# Inputs the fuzzing above found to break the contract (tracebacks, non-finite JSON, memory),
# kept as fixed examples so that the default profile checks every one of them whatever the
# random draws: each is one small edit of the valid inputs.
def _csv_edit(content: bytes, edit) -> bytes:
    table = Table.parse(content)
    edit(table.rows[0], table.rows[1:])
    return table.render()


def _set_column(names, factor=None, value=None, rows=slice(None)):
    def edit(header, data):
        bare = [split_name_unit(field)[0] for field in header]  # "position [um]": "position"
        for name in names:
            j = header.index(name) if name in header else bare.index(name)
            for row in data[rows]:
                row[j] = value if value is not None else repr(float(row[j]) * factor)
    return edit


def _model_edit(content: bytes, edit, rebuild=False) -> bytes:
    doc = json.loads(content)
    edit(doc)
    if rebuild:
        doc = _rebuilt_inverse(doc)
    return json.dumps(doc, indent=2, allow_nan=True).encode()


def _scaled_weights(block, factor):
    def edit(doc):
        doc[block]["weights"] = [w * factor for w in doc[block]["weights"]]
    return edit


def _fit_range(doc):
    doc["fit"]["input_range"] = [-2e300, 2e300]


def _scaled_thresholds(factor):
    def edit(doc):
        doc["play"]["thresholds"] = [r * factor for r in doc["play"]["thresholds"]]
    return edit


def _model_line(content: bytes, line: bytes) -> bytes:
    """A run CSV with its "# model_sha256:" line replaced by ``line`` (dropped for b"")."""
    rows = content.splitlines(keepends=True)
    assert rows[0].startswith(b"# model_sha256: ")
    return line + b"".join(rows[1:])


FOUND = {
    # a JSON integer beyond double precision in the fit or dynamics block: OverflowError
    "fit-range-big-integer": (
        "predict-model", (), lambda b: _model_edit(
            b["model"], lambda d: d["fit"]["input_range"].__setitem__(0, -10**400))),
    "lambda-big-integer": (
        "simulate-model", (), lambda b: _model_edit(
            b["model"], lambda d: d["dynamics"].__setitem__("lambda", 10**400))),
    # an input range of +-2e300 A: OverflowError in controller_setup (input_scale**2)
    "huge-input-range": ("export-c-model", (), lambda b: _model_edit(b["model"], _fit_range)),
    # tiny, still invertible weights: ZeroDivisionError in the compiled loops
    "tiny-play-weights-simulate": (
        "simulate-model", ("--plant", "synthetic"),
        lambda b: _model_edit(b["model"], _scaled_weights("play", 1e-9), rebuild=True)),
    "tiny-deadzone-weights-replay": (
        "replay-model", (),
        lambda b: _model_edit(b["model"], _scaled_weights("deadzone", 1e-12), rebuild=True)),
    "run-reference-position-1e9": (
        "replay-run", (), lambda b: _csv_edit(b["run"], _set_column(["reference", "position"],
                                                                     factor=1e9))),
    # --resample of a log with one far time stamp: OverflowError, ValueError, MemoryError
    "resample-time-minus-1e308": (
        "predict-log", ("--resample",),
        lambda b: _csv_edit(b["log"], _set_column(["time [s]"], value="-1e308", rows=slice(1)))),
    "resample-time-1e10": (
        "compensate-traj", ("--resample", "--check"),
        lambda b: _csv_edit(b["traj"], _set_column(["time [s]"], value="1e10",
                                                   rows=slice(-1, None)))),
    # simulate --reference of a run whose time is scaled: the grid is built before the step cap
    "reference-time-1e9": (
        "simulate-run", (), lambda b: _csv_edit(b["run"], _set_column(["time"], factor=1e9))),
    # one huge position in a run: inf tracking metrics reach the JSON writer
    "run-position-1e300-json": (
        "replay-run", ("--closed-loop", "--json"),
        lambda b: _csv_edit(b["run"], _set_column(["position"], value="1e300", rows=slice(1)))),
    # a non-finite fit metric is read, then written back: ValueError in to_json
    "fit-metric-infinity": (
        "dynamics-model", (), lambda b: _model_edit(
            b["model"], lambda d: d["fit"].__setitem__("max_error_percent_of_peak", math.inf))),
    # one huge estimate in a run: OverflowError in matplotlib's tick formatting
    "run-sigma-hat-1e308": (
        "report-run", ("--format", "md"),
        lambda b: _csv_edit(b["run"], _set_column(["sigma_hat"], value="1e308",
                                                  rows=slice(100, 101)))),
    # a log value of 1.7e308 in the report's fit figure: matplotlib's axis overflowed
    # (a warning) or its ticker raised ValueError (arange: cannot compute length)
    "report-log-displacement-1e308": (
        "report-long_log", ("--format", "md"),
        lambda b: _csv_edit(b["long_log"], _set_column(["displacement [um]"], value="1.7e308",
                                                       rows=slice(1)))),
    # --- issue 15's leftovers: raw numpy warnings, tiny weights, the run's model line
    # play thresholds of 1e308: the representability probe computed 0 * inf
    "play-thresholds-1e308": (
        "predict-model", (), lambda b: _model_edit(b["model"], _scaled_thresholds(1e308))),
    # play weights of 1e-200: P_i P_{i-1} underflowed to 0 in the inverse (divide by zero)
    "tiny-play-weights-1e-200": (
        "compensate-model", ("--check",),
        lambda b: _model_edit(b["model"], _scaled_weights("play", 1e-200), rebuild=True)),
    # subnormal play weights: no inverse in double precision (1/p_0 overflows), refused by name
    "subnormal-play-weights": (
        "predict-model", (), lambda b: _model_edit(b["model"], _scaled_weights("play", 1e-310))),
    # an inverse weight of -1e308: the inverse check's difference overflowed
    "inverse-weight-minus-1e308": (
        "simulate-model", ("--json",), lambda b: _model_edit(
            b["model"], lambda d: d["inverse"]["play"]["weights"].__setitem__(0, -1e308))),
    # tiny dead-zone weights on the demo plant: a division by zero in the compiled inverse
    "tiny-deadzone-weights-simulate": (
        "simulate-model", ("--plant", "synthetic"),
        lambda b: _model_edit(b["model"], _scaled_weights("deadzone", 1e-12), rebuild=True)),
    # current limits of +-2e300 in closed loop: the controller squared their half-range
    "huge-input-range-simulate": (
        "simulate-model", ("--json",), lambda b: _model_edit(b["model"], _fit_range)),
    # a flat step response, and one of 1e300 um: the lambda search's squares overflowed
    "steps-flat": (
        "dynamics-steps", (),
        lambda b: _csv_edit(b["steps"], _set_column(["displacement [um]"], value="250"))),
    "steps-displacement-1e300": (
        "dynamics-steps", ("--json",),
        lambda b: _csv_edit(b["steps"], _set_column(["displacement [um]"], factor=1e300))),
    # recorded positions of 1e300: the recorded run's rms squared them
    "run-position-1e300-closed-loop": (
        "replay-run", ("--closed-loop", "--json"),
        lambda b: _csv_edit(b["run"], _set_column(["position"], factor=1e300))),
    # the run recorded with another model (a warning), or without the line (a note)
    "run-of-another-model": (
        "replay-run", ("--json",),
        lambda b: _model_line(b["run"], b"# model_sha256: " + b"0" * 64 + b"\n")),
    "run-without-model-line": ("replay-run", (), lambda b: _model_line(b["run"], b"")),
    # a run's time scaled by 1e300: "recorded one step in" a 300-digit integer (heavy profile)
    "run-time-1e300": (
        "replay-run", (), lambda b: _csv_edit(b["run"], _set_column(["time"], factor=1e300))),
    # --resample to 1e303 samples: the count was printed with all its 304 digits
    "resample-time-1e300": (
        "predict-log", ("--resample",),
        lambda b: _csv_edit(b["log"], _set_column(["time [s]"], value="1e300",
                                                  rows=slice(-1, None)))),
}


@pytest.mark.parametrize("name", FOUND)
def test_found_by_fuzzing(base, name):
    case_id, options, mutate = FOUND[name]
    case = {_id(c): c for c in LOG_CASES + MODEL_CASES}[case_id]
    files = dict(base)
    files[case.fuzzed] = mutate(base)
    check_contract(case, files, options, via_stdin=False)
