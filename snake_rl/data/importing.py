"""Import a real robot's logs as a trajectory database: ``python -m snake_rl.data.import LOG ... --out DIR``.

A log is a table (CSV, Parquet or HDF5; or a Minari dataset with ``--minari ID``) of samples: the
time, the desired tip, the measured tip, the controller's set-point and, optionally, the joint
readings, their rates and references and the torques. The column names and units come from a
YAML mapping (:class:`ImportMapping`; the defaults, shipped as ``conf/import/default.yaml``, are
the columns :func:`snake_rl.data.export.export_table` writes). Each run (a file, or the rows of one
value of the ``run`` column) becomes one database row.

Everything is validated before anything is written (:func:`read_runs`, :func:`validate_run`):
time strictly increasing; a uniform sample time (within ``validation.dt_tolerance``) or, with
``--resample DT``, linear interpolation onto a grid of DT seconds that bridges NaN cells and time
steps up to ``validation.max_gap`` seconds; no NaN otherwise; every position within the arm's reach
(+ ``validation.reach_margin``) and in metres (millimetres labelled metres, and the reverse, are
recognised and named). A refusal is an :class:`LogImportError` naming the file, the row (0-based
data row, the header not counted) and the column; the command prints it as one line and exits 2.
The database is written by :func:`snake_rl.data.storage.write_database` (atomic, with the sha256 of
every array); its ``config`` has ``source: import`` and no robot model (:func:`has_robot_model`),
so the tools that need a simulator of the robot refuse it, naming the offline evaluation instead.

This module imports no torch at module level: a refused log is reported before torch starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.resources
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import yaml

from snake_rl.checks import (
    Rule,
    check_fields,
    checked,
    int_list,
    nonnegative_real,
    one_of,
    positive_int,
    positive_real,
)
from snake_rl.errors import ConfigError, UserError, debug_requested, report_and_exit

PROG = "snake_rl.data.import"
DEFAULT_MAPPING = Path(str(importlib.resources.files("snake_rl.conf"))) / "import" / "default.yaml"
#: The ``config.source`` of an imported database (a database without a simulator of its robot).
SOURCE = "import"
CSV_SUFFIXES = (".csv",)
PARQUET_SUFFIXES = (".parquet", ".pq")
HDF5_SUFFIXES = (".h5", ".hdf5")
#: Unit factors to SI.
TIME_UNITS = {"s": 1.0, "ms": 1e-3}
POSITION_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
TORQUE_UNITS = {"N m": 1.0, "N mm": 1e-3}
#: Significant digits of the recorded sample time (the mean step of the log's clock).
SAMPLE_DT_DIGITS = 6
#: Relative round-off (of a time / a step) below which a grid point or a gap bound counts as reached.
TIME_ROUNDOFF = 1e-9
#: A position beyond the reach is named "millimetres" when the log's largest |x| exceeds this
#: multiple of the reach and fits within it once divided by 1000.
MM_HINT_RATIO = 10.0
POSITION_KEYS = ("x_des", "x_meas", "x_set", "x_tip")
JOINT_KEYS = ("q", "qd", "q_ref", "torque")
REQUIRED = ("x_des", "x_meas")


class LogImportError(UserError):
    """A log that cannot be imported; the message names the file, the row and the column."""


# ----------------------------------------------------------------------------- the mapping
def _xyz(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(s, str) and s for s in v)


def _joints(v: Any) -> bool:
    return (isinstance(v, str) and "{i}" in v) or (isinstance(v, (list, tuple)) and all(isinstance(s, str) for s in v))


XYZ = Rule("a list of three column names", _xyz)
JOINTS = Rule("a column template with {i} (0 .. 2N - 1) or a list of 2N column names", _joints)
NAME = Rule("a column name", lambda v: isinstance(v, str) and bool(v))


@dataclass
class Columns:
    time: str = checked("t", NAME)
    run: Optional[str] = checked("run", NAME.or_none())
    name: Optional[str] = checked("name", NAME.or_none())
    x_des: list = checked(default_factory=lambda: ["x_des_x", "x_des_y", "x_des_z"], rule=XYZ)
    x_meas: list = checked(default_factory=lambda: ["x_meas_x", "x_meas_y", "x_meas_z"], rule=XYZ)
    x_set: Optional[list] = checked(default_factory=lambda: ["x_set_x", "x_set_y", "x_set_z"], rule=XYZ.or_none())
    x_tip: Optional[list] = checked(default_factory=lambda: ["x_tip_x", "x_tip_y", "x_tip_z"], rule=XYZ.or_none())
    q: Any = checked("q_{i}", JOINTS.or_none())
    qd: Any = checked("qd_{i}", JOINTS.or_none())
    q_ref: Any = checked("q_ref_{i}", JOINTS.or_none())
    torque: Any = checked("torque_{i}", JOINTS.or_none())


@dataclass
class Units:
    time: str = checked("s", one_of(tuple(TIME_UNITS)))
    position: str = checked("m", one_of(tuple(POSITION_UNITS)))
    angle: str = checked("rad", one_of(tuple(ANGLE_UNITS)))
    torque: str = checked("N m", one_of(tuple(TORQUE_UNITS)))


@dataclass
class Arm:
    n_links: int = checked(10, positive_int())
    link_length: Any = checked(0.1, Rule("a length > 0 (m) or a list of n_links of them", lambda v: _lengths_ok(v)))
    link_mass: Any = checked(0.1, Rule("a mass > 0 (kg) or a list of n_links of them", lambda v: _lengths_ok(v)))

    def cross_checks(self, prefix: str) -> None:
        for name in ("link_length", "link_mass"):
            v = getattr(self, name)
            if isinstance(v, (list, tuple)) and len(v) != self.n_links:
                raise ConfigError(
                    f"config field {prefix}.{name} must be one value or {self.n_links} (arm.n_links), got {v!r}"
                )

    @property
    def reach(self) -> float:
        v = self.link_length
        return float(sum(v)) if isinstance(v, (list, tuple)) else float(v) * self.n_links


def _lengths_ok(v: Any) -> bool:
    vals = v if isinstance(v, (list, tuple)) else [v]
    return bool(vals) and all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in vals)


@dataclass
class Validation:
    dt_tolerance: float = checked(0.01, positive_real())
    max_gap: float = checked(0.1, nonnegative_real())
    reach_margin: float = checked(0.05, nonnegative_real())
    min_extent: float = checked(0.01, nonnegative_real())


@dataclass
class Residual:
    """The residual layout (``--residual``: :mod:`snake_rl.data.residual_import`): its extra columns
    and the MDP the log is read into (docs/data.md, "Importing a residual log")."""

    trajectory: Optional[str] = checked("trajectory", NAME.or_none())
    offset: Optional[list] = checked(default_factory=lambda: ["offset_x", "offset_y", "offset_z"], rule=XYZ.or_none())
    ahead: Optional[str] = checked(
        "ahead_{h}_{axis}",
        Rule(
            "a column template with {h} and {axis}", lambda v: isinstance(v, str) and "{h}" in v and "{axis}" in v
        ).or_none(),
    )
    behaviour: Optional[list] = checked(
        default_factory=lambda: ["behaviour_x", "behaviour_y", "behaviour_z"], rule=XYZ.or_none()
    )
    tip_error: Optional[str] = checked("tip_error", NAME.or_none())
    lookahead: list = checked(default_factory=lambda: [1, 5, 10], rule=int_list())
    feature_scale: float = checked(0.01, positive_real())
    offset_bound: float = checked(0.03, positive_real())
    samples_per_episode: int = checked(100, positive_int())
    reward: str = checked("x_meas", one_of(("x_meas", "x_tip")))
    excitation: str = checked("unknown", NAME)
    excitation_amplitude: Optional[float] = checked(None, positive_real().or_none())

    def cross_checks(self, prefix: str) -> None:
        amp = self.excitation_amplitude
        if amp is not None and amp > self.offset_bound:
            raise ConfigError(
                f"config field {prefix}.excitation_amplitude must be a number in (0, {self.offset_bound:g}] m "
                f"(the excitation stays within {prefix}.offset_bound), got {amp!r}"
            )


@dataclass
class ImportMapping:
    """The YAML mapping of :mod:`snake_rl.data.importing` (``conf/import/default.yaml`` documents every field)."""

    columns: Columns = field(default_factory=Columns)
    units: Units = field(default_factory=Units)
    arm: Arm = field(default_factory=Arm)
    controller: str = checked("unknown", NAME)
    dtype: str = checked("float32", one_of(("float32", "float64")))
    validation: Validation = field(default_factory=Validation)
    residual: Residual = field(default_factory=Residual)

    @property
    def n_dof(self) -> int:
        return 2 * self.arm.n_links

    def joint_columns(self, key: str) -> Optional[list[str]]:
        spec = getattr(self.columns, key)
        if spec is None:
            return None
        if isinstance(spec, str):
            return [spec.format(i=i) for i in range(self.n_dof)]
        if len(spec) != self.n_dof:
            raise ConfigError(
                f"config field columns.{key} must name {self.n_dof} columns (2 x arm.n_links), got {len(spec)}"
            )
        return list(spec)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_SECTIONS = {"columns": Columns, "units": Units, "arm": Arm, "validation": Validation, "residual": Residual}


def load_mapping(path: Optional[Path] = None) -> ImportMapping:
    """The mapping of ``path`` over the defaults (``conf/import/default.yaml``); errors name the field."""
    base = yaml.safe_load(DEFAULT_MAPPING.read_text()) or {}
    user = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"--mapping: {path} is not a file")
        try:
            user = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"--mapping: {path} is not valid YAML: {exc}") from exc
        if not isinstance(user, dict):
            raise ConfigError(
                f"--mapping: {path} must hold a YAML mapping of {sorted(_SECTIONS) + ['controller', 'dtype']}"
            )
    allowed = {f.name for f in dataclasses.fields(ImportMapping)}
    unknown = sorted(set(user) - allowed)
    if unknown:
        raise ConfigError(f"mapping: unknown field(s) {unknown}; allowed {sorted(allowed)}")
    kw = {}
    for name in allowed:
        value = user.get(name, base.get(name))
        if name in _SECTIONS:
            schema = _SECTIONS[name]
            section = dict(base.get(name) or {})
            extra = user.get(name) or {}
            if not isinstance(extra, dict):
                raise ConfigError(f"config field {name} must be a mapping, got {extra!r}")
            names = {f.name for f in dataclasses.fields(schema)}
            bad = sorted(set(extra) - names)
            if bad:
                raise ConfigError(f"mapping: unknown field(s) {[f'{name}.{b}' for b in bad]}; allowed {sorted(names)}")
            section.update(extra)
            value = schema(**section)
            check_fields(value, name)
        kw[name] = value
    mapping = ImportMapping(**kw)
    check_fields(mapping, "")
    return mapping


# ----------------------------------------------------------------------------- reading tables
@dataclass
class Table:
    """One file's columns: ``numeric`` float64 arrays (NaN for an empty cell), ``text`` string arrays."""

    path: str
    numeric: dict
    text: dict
    n_rows: int


def _numeric_or_refuse(path: Path, name: str, cells) -> np.ndarray:
    """A text column as float64 (empty or ``nan`` cells NaN); the first other non-number is refused by row."""
    arr = np.empty(len(cells))
    for r, v in enumerate(cells):
        v = "" if v is None else str(v).strip()
        if v == "" or v.lower() == "nan":
            arr[r] = np.nan
            continue
        try:
            arr[r] = float(v)
        except ValueError:
            raise LogImportError(f"{path} row {r}, column {name}: {v!r} is not a number") from None
    return arr


def _csv_table(path: Path, text_columns: set) -> Table:
    """A CSV file: read by pyarrow's multithreaded parser where installed (the ``import`` extra), else
    by Python's ``csv`` module; either way a non-numeric cell is refused naming its row and column."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:
        return _csv_table_python(path, text_columns)
    try:
        with open(path, newline="") as fh:
            header = [h.strip() for h in fh.readline().rstrip("\r\n").split(",")]
        table = pacsv.read_csv(
            path,
            convert_options=pacsv.ConvertOptions(
                column_types={n: pa.string() for n in header if n in text_columns}, strings_can_be_null=False
            ),
        )
    except pa.ArrowInvalid as exc:  # a ragged row, an unreadable file: Python's reader names the row
        if "expected" in str(exc).lower() and "columns" in str(exc).lower():
            return _csv_table_python(path, text_columns)
        raise LogImportError(f"{path}: not a CSV table ({exc})") from None
    numeric, text = {}, {}
    for name in table.column_names:
        col = table.column(name)
        key = name.strip()
        if key in text_columns:
            text[key] = np.asarray([str(v) for v in col.to_pylist()], dtype=object)
        elif pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_null(col.type):
            numeric[key] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
        else:
            numeric[key] = _numeric_or_refuse(path, key, col.to_pylist())
    return Table(str(path), numeric, text, table.num_rows)


def _csv_table_python(path: Path, text_columns: set) -> Table:
    import csv

    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise LogImportError(f"{path}: empty file (no header row)") from None
        header = [h.strip() for h in header]
        cells = [[] for _ in header]
        for r, line in enumerate(reader):
            if len(line) != len(header):
                raise LogImportError(f"{path} row {r}: {len(line)} cells, the header has {len(header)} columns")
            for c, v in enumerate(line):
                cells[c].append(v.strip())
    numeric, text = {}, {}
    for name, col in zip(header, cells):
        if name in text_columns:
            text[name] = np.asarray(col, dtype=object)
            continue
        numeric[name] = _numeric_or_refuse(path, name, col)
    return Table(str(path), numeric, text, len(cells[0]) if cells else 0)


def _parquet_table(path: Path, text_columns: set) -> Table:
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise LogImportError(f"{path}: reading Parquet needs pyarrow: pip install 'snake_rl[import]'") from exc
    table = pq.read_table(path)
    numeric, text = {}, {}
    for name in table.column_names:
        col = table.column(name)
        if name in text_columns:
            text[name] = np.asarray([str(v) for v in col.to_pylist()], dtype=object)
            continue
        try:
            numeric[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
        except (TypeError, ValueError):
            raise LogImportError(f"{path}, column {name}: not numeric ({col.type})") from None
    return Table(str(path), numeric, text, table.num_rows)


def _hdf5_table(path: Path, text_columns: set) -> Table:
    try:
        import h5py
    except ImportError as exc:
        raise LogImportError(f"{path}: reading HDF5 needs h5py: pip install 'snake_rl[data]'") from exc
    numeric, text = {}, {}
    with h5py.File(path, "r") as f:
        for name, ds in f.items():
            if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
                continue
            if name in text_columns:
                text[name] = np.asarray([v.decode() if isinstance(v, bytes) else str(v) for v in ds[()]], dtype=object)
            else:
                try:
                    numeric[name] = np.asarray(ds[()], dtype=np.float64)
                except (TypeError, ValueError):
                    raise LogImportError(f"{path}, column {name}: not numeric ({ds.dtype})") from None
    lengths = {len(v) for v in (*numeric.values(), *text.values())}
    if len(lengths) > 1:
        raise LogImportError(f"{path}: its 1-d datasets differ in length ({sorted(lengths)}); a log is a table")
    return Table(str(path), numeric, text, lengths.pop() if lengths else 0)


def read_table(path: Path, text_columns: set) -> Table:
    """A CSV, Parquet or HDF5 file (by its suffix) as a :class:`Table`."""
    path = Path(path)
    if not path.is_file():
        raise LogImportError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix in CSV_SUFFIXES:
        return _csv_table(path, text_columns)
    if suffix in PARQUET_SUFFIXES:
        return _parquet_table(path, text_columns)
    if suffix in HDF5_SUFFIXES:
        return _hdf5_table(path, text_columns)
    raise LogImportError(
        f"{path}: unknown log format {suffix!r}; allowed {CSV_SUFFIXES + PARQUET_SUFFIXES + HDF5_SUFFIXES} "
        "(or --minari DATASET_ID)"
    )


# ----------------------------------------------------------------------------- runs
@dataclass
class Run:
    """One run of a log in SI units: ``t`` (T,) and ``arrays`` {key: (T, d)}; ``source`` names it in errors."""

    source: str
    name: str
    t: np.ndarray
    arrays: dict
    rows: np.ndarray  # the file's data row of every sample (for the messages)


def _columns_of(mapping: ImportMapping) -> dict:
    """``{key: [column names] or None}`` of every mapped array."""
    c = mapping.columns
    out = {key: getattr(c, key) for key in POSITION_KEYS}
    out.update({key: mapping.joint_columns(key) for key in JOINT_KEYS})
    return out


def _run_label(v: Any) -> str:
    """A run id as text: an integral number without its ``.0``."""
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def runs_of_table(table: Table, mapping: ImportMapping) -> tuple[list[Run], list[str]]:
    """Split a table into runs (the ``run`` column, else one run), in SI units; ``(runs, absent keys)``."""
    c, u = mapping.columns, mapping.units
    have = set(table.numeric)
    if c.time not in have:
        raise LogImportError(
            f"{table.path}: column {c.time!r} (columns.time) not found; the file has {sorted(have | set(table.text))}"
        )
    factors = {k: POSITION_UNITS[u.position] for k in POSITION_KEYS}
    factors.update(q=ANGLE_UNITS[u.angle], qd=ANGLE_UNITS[u.angle], q_ref=ANGLE_UNITS[u.angle])
    factors["torque"] = TORQUE_UNITS[u.torque]
    arrays, absent = {}, []
    for key, names in _columns_of(mapping).items():
        if names is None:
            absent.append(key)
            continue
        missing = [n for n in names if n not in have]
        if missing and (key in REQUIRED or len(missing) < len(names)):
            raise LogImportError(
                f"{table.path}: column {missing[0]!r} (columns.{key}) not found; the file has "
                f"{sorted(have | set(table.text))}"
            )
        if missing:
            absent.append(key)
            continue
        arrays[key] = (np.stack([table.numeric[n] for n in names], -1) * factors[key], names)
    t = table.numeric[c.time] * TIME_UNITS[u.time]
    rows = np.arange(table.n_rows)
    if c.run is not None and (c.run in table.text or c.run in table.numeric):
        ids = table.text[c.run] if c.run in table.text else table.numeric[c.run]
        order = list(dict.fromkeys(ids.tolist()))
        groups = [(_run_label(v), ids == v) for v in order]
    else:
        groups = [(Path(table.path).stem, np.ones(table.n_rows, dtype=bool))]
    runs = []
    for value, sel in groups:
        name = value
        if c.name is not None and c.name in table.text:
            name = str(table.text[c.name][sel][0])
        label = table.path if len(groups) == 1 else f"{table.path} (run {value})"
        runs.append(Run(label, name, t[sel], {k: (v[sel], n) for k, (v, n) in arrays.items()}, rows[sel]))
    return runs, absent


def _refuse(run: Run, i: int, column: str, what: str) -> None:
    raise LogImportError(f"{run.source} row {int(run.rows[i])}, column {column}: {what}")


def _check_time(run: Run, column: str) -> None:
    t = run.t
    if len(t) < 2:
        raise LogImportError(f"{run.source}: {len(t)} sample(s); a run needs at least 2")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        _refuse(run, bad[0], column, "the time is missing (NaN)")
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        i = bad[0] + 1
        _refuse(
            run,
            i,
            column,
            f"time {t[i]:g} s is not after the previous row's {t[i - 1]:g} s (it must increase strictly)",
        )


def _check_uniform(run: Run, column: str, tol: float) -> float:
    step = np.diff(run.t)
    dt = float(np.median(step))
    bad = np.flatnonzero(np.abs(step - dt) > tol * dt)
    if bad.size:
        i = bad[0] + 1
        _refuse(
            run,
            i,
            column,
            f"time step {step[bad[0]]:g} s differs from the log's sample time {dt:g} s by more than "
            f"validation.dt_tolerance ({tol:g} of it); resample with --resample DT",
        )
    return dt


def _check_finite(run: Run) -> None:
    for key, (v, names) in run.arrays.items():
        bad = np.argwhere(~np.isfinite(v))
        if bad.size:
            i, j = bad[0]
            _refuse(
                run, i, names[j], "missing value (NaN); --resample DT interpolates holes up to validation.max_gap s"
            )


def _resample(run: Run, column: str, dt: float, max_gap: float) -> Run:
    """Linear interpolation of every column onto ``t0 + k dt``; holes longer than ``max_gap`` are refused."""
    t = run.t
    grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + TIME_ROUNDOFF)) + 1)
    if len(grid) < 2:
        raise LogImportError(f"{run.source}: {t[-1] - t[0]:g} s of log is shorter than --resample {dt:g} s")
    step = np.diff(t)
    bad = np.flatnonzero(step > max_gap * (1 + TIME_ROUNDOFF))
    if bad.size:
        i = bad[0] + 1
        _refuse(
            run,
            i,
            column,
            f"a gap of {step[bad[0]]:g} s since the previous row, more than validation.max_gap ({max_gap:g} s)",
        )
    out = {}
    for key, (v, names) in run.arrays.items():
        cols = []
        for j, name in enumerate(names):
            ok = np.isfinite(v[:, j])
            if ok.sum() < 2 or not ok[0] or not ok[-1]:
                i = int(np.flatnonzero(~ok)[0])
                _refuse(run, i, name, "missing value (NaN) at the start or end of the run: nothing to interpolate from")
            tv = t[ok]
            hole = np.diff(tv)
            bad = np.flatnonzero(hole > max_gap * (1 + TIME_ROUNDOFF))
            if bad.size:
                i = int(np.flatnonzero(t == tv[bad[0]])[0]) + 1
                _refuse(
                    run,
                    i,
                    name,
                    f"missing values (NaN) over {hole[bad[0]]:g} s, more than validation.max_gap ({max_gap:g} s)",
                )
            cols.append(np.interp(grid, tv, v[ok, j]))
        out[key] = (np.stack(cols, -1), names)
    rows = np.searchsorted(t, grid, side="right") - 1
    return Run(run.source, run.name, grid, out, run.rows[rows.clip(0, len(t) - 1)])


def _check_positions(run: Run, mapping: ImportMapping) -> None:
    reach, margin = mapping.arm.reach, mapping.validation.reach_margin
    unit = mapping.units.position
    for key in POSITION_KEYS:
        if key not in run.arrays:
            continue
        v, names = run.arrays[key]
        norm = np.linalg.norm(v, axis=-1)
        bad = np.flatnonzero(norm > reach + margin)
        if bad.size:
            i = int(bad[0])
            j = int(np.argmax(np.abs(v[i])))
            hint = ""
            big = float(norm.max())
            if big * POSITION_UNITS["mm"] <= reach + margin and big > MM_HINT_RATIO * reach:
                hint = f": the positions look like millimetres; set units.position: mm in the mapping (now {unit})"
            _refuse(
                run,
                i,
                names[j],
                f"|{key}| = {norm[i]:.4g} m is beyond the arm's reach ({reach:g} m + validation.reach_margin "
                f"{margin:g} m){hint}",
            )
    v, names = run.arrays["x_des"]
    extent = float(np.linalg.norm(v, axis=-1).max())
    if extent < mapping.validation.min_extent * reach:
        raise LogImportError(
            f"{run.source}, columns {names}: the desired tip stays within {extent:.3g} m of the base, under "
            f"validation.min_extent ({mapping.validation.min_extent:g}) x the reach {reach:g} m: the positions look "
            f"like metres read as {unit}; check units.position"
        )


def validate_run(run: Run, mapping: ImportMapping, resample: Optional[float]) -> tuple[Run, float]:
    """The checks of the module docstring on one run; ``(run on its final time grid, sample time)``."""
    column = mapping.columns.time
    _check_time(run, column)
    if resample is None:
        dt = _check_uniform(run, column, mapping.validation.dt_tolerance)
        _check_finite(run)
    else:
        run, dt = _resample(run, column, float(resample), mapping.validation.max_gap), float(resample)
    _check_positions(run, mapping)
    return run, dt


def minari_runs(dataset_id: str, mapping: ImportMapping, sample_dt: Optional[float]) -> tuple[list[Run], list[str]]:
    """The episodes of a Minari dataset (observation = measured tip, action = set-point,
    ``infos["desired"]`` = desired tip, ``infos["t"]`` = time when present) as runs."""
    try:
        import minari
    except ImportError as exc:
        raise LogImportError("--minari needs minari: pip install 'snake_rl[data]'") from exc
    try:
        ds = minari.load_dataset(dataset_id)
    except Exception as exc:  # not found, unreadable
        raise LogImportError(f"--minari {dataset_id}: cannot load it ({type(exc).__name__}: {exc})") from exc
    runs = []
    for ep in ds.iterate_episodes():
        src = f"minari {dataset_id} episode {ep.id}"
        obs = np.asarray(ep.observations, dtype=np.float64)
        act = np.asarray(ep.actions, dtype=np.float64)
        infos = ep.infos or {}
        if obs.ndim != 2 or obs.shape[-1] != 3 or act.shape[-1:] != (3,) or "desired" not in infos:
            raise LogImportError(
                f"{src}: needs observations (n + 1, 3) = measured tip, actions (n, 3) = set-point and "
                f"infos['desired'] (n + 1, 3); got observations {obs.shape}, actions {act.shape}, infos {sorted(infos)}"
            )
        des = np.asarray(infos["desired"], dtype=np.float64)
        if "t" in infos:
            t = np.asarray(infos["t"], dtype=np.float64)
        elif sample_dt is not None:
            t = sample_dt * np.arange(len(obs))
        else:
            raise LogImportError(f"{src}: no infos['t']; give the sample time with --sample-dt DT")
        x_set = np.concatenate([act, act[-1:]], 0)  # the last sample's set-point is not in a Minari episode
        scale = POSITION_UNITS[mapping.units.position]
        arrays = {
            "x_meas": (obs * scale, ["observations[0]", "observations[1]", "observations[2]"]),
            "x_des": (des * scale, ["infos.desired[0]", "infos.desired[1]", "infos.desired[2]"]),
            "x_set": (x_set * scale, ["actions[0]", "actions[1]", "actions[2]"]),
        }
        runs.append(Run(src, f"episode_{ep.id}", t, arrays, np.arange(len(t))))
    if not runs:
        raise LogImportError(f"--minari {dataset_id}: the dataset has no episodes")
    return runs, ["x_tip", *JOINT_KEYS]


def read_runs(
    paths: Sequence[Path], mapping: ImportMapping, resample: Optional[float] = None
) -> tuple[list[Run], list[str]]:
    """Every run of the files, validated, on one sample time: ``(runs, absent keys, sample_dt)``."""
    c = mapping.columns
    text = {n for n in (c.run, c.name) if n is not None}
    runs, absent_sets = [], []
    for p in paths:
        table = read_table(Path(p), text)
        rs, absent = runs_of_table(table, mapping)
        runs.extend(rs)
        absent_sets.append((str(p), set(absent)))
    first = absent_sets[0][1]
    for p, a in absent_sets[1:]:
        if a != first:
            raise LogImportError(
                f"{p}: holds columns for {sorted(first ^ a)} unlike {absent_sets[0][0]}; all logs need the same columns"
            )
    return _finish(runs, mapping, resample), sorted(first)


def _finish(runs: list[Run], mapping: ImportMapping, resample: Optional[float]) -> list[Run]:
    out, dts = [], []
    for run in runs:
        r, dt = validate_run(run, mapping, resample)
        out.append(r)
        dts.append(dt)
    ref = dts[0]
    for run, dt in zip(out[1:], dts[1:]):
        if abs(dt - ref) > mapping.validation.dt_tolerance * ref:
            raise LogImportError(
                f"{run.source}: sample time {dt:g} s, {out[0].source} has {ref:g} s; one database has one sample "
                "time: resample with --resample DT"
            )
    return out


def segment_runs(runs: list[Run], n: Optional[int]) -> tuple[list[Run], int]:
    """Runs of equal length: ``n`` samples each (consecutive windows, the remainder dropped), or all
    runs as they are when ``n`` is None and they have one length. Returns ``(runs, samples dropped)``."""
    if n is None:
        lengths = {len(r.t) for r in runs}
        if len(lengths) > 1:
            short = min(runs, key=lambda r: len(r.t))
            raise LogImportError(
                f"{short.source}: {len(short.t)} samples, other runs have {sorted(lengths)}: a database's rows have "
                "one length; cut the runs into windows with --segment N (samples)"
            )
        return runs, 0
    out, dropped = [], 0
    for r in runs:
        k = len(r.t) // n
        if k == 0:
            raise LogImportError(f"{r.source}: {len(r.t)} samples, fewer than --segment {n}")
        for s in range(k):
            sl = slice(s * n, (s + 1) * n)
            out.append(
                Run(
                    r.source,
                    r.name if k == 1 else f"{r.name}#{s}",
                    r.t[sl],
                    {key: (v[sl], c) for key, (v, c) in r.arrays.items()},
                    r.rows[sl],
                )
            )
        dropped += len(r.t) - k * n
    return out, dropped


# ----------------------------------------------------------------------------- writing
def has_robot_model(meta: dict) -> bool:
    """Whether a database's robot can be simulated: False for an imported one (``config.source: import``)."""
    return (meta.get("config") or {}).get("source") != SOURCE


def refuse_without_robot(meta: dict, what: str) -> None:
    """ConfigError for ``what`` (a closed-loop evaluation, an online env) on a database without a robot model."""
    if not has_robot_model(meta):
        raise ConfigError(
            f"{what} needs a simulator of the robot, and this database was imported from a robot's logs "
            "(config.source: import): score a corrector on its held-out logged rows with "
            "python -m snake_rl.evaluation.offline RUN_DIR; the real closed-loop number needs the robot"
        )


def write_imported(
    runs: list[Run],
    absent: list[str],
    sample_dt: float,
    out: Path,
    mapping: ImportMapping,
    *,
    samples_per_episode: Optional[int] = None,
    overwrite: bool = False,
    sources: Optional[list] = None,
    dropped: int = 0,
    resample: Optional[float] = None,
) -> Path:
    """Write ``runs`` (validated, one length) as a database at ``out`` (atomic, with checksums)."""
    import torch
    from tensordict import TensorDict

    from snake_rl.data.storage import write_database
    from snake_rl.dtypes import float_dtype

    n_samples = len(runs[0].t)
    spe = int(samples_per_episode or n_samples - 1)
    if not 1 <= spe <= n_samples - 1:
        raise ConfigError(f"--samples-per-episode must be an integer in [1, {n_samples - 1}], got {spe}")
    dtype = float_dtype(mapping.dtype)
    n_dof = mapping.n_dof

    def stack(key):
        if key in runs[0].arrays:
            return np.stack([r.arrays[key][0] for r in runs])
        if key == "x_set":
            return stack("x_des")
        if key == "x_tip":
            return stack("x_meas")
        return np.zeros((len(runs), n_samples, n_dof))

    t = np.stack([r.t - r.t[0] for r in runs])
    data = {"t": t, **{k: stack(k) for k in (*POSITION_KEYS, *JOINT_KEYS)}}
    samples = TensorDict(
        {k: torch.from_numpy(np.ascontiguousarray(v)).to(dtype) for k, v in data.items()},
        batch_size=[len(runs), n_samples],
    )
    duration = float((n_samples - 1) * sample_dt)
    imputed = {"x_set": "x_des", "x_tip": "x_meas", **{k: "zeros" for k in JOINT_KEYS}}
    info = {
        "sources": sources or [],
        "runs": [{"source": r.source, "name": r.name, "t0": float(r.t[0])} for r in runs],
        "absent": absent,
        "imputed": {k: imputed[k] for k in absent},
        "resample": resample,
        "segment_dropped_samples": int(dropped),
        "units": dataclasses.asdict(mapping.units),
    }
    config = {
        "source": SOURCE,
        "controller": mapping.controller,
        "arm": dataclasses.asdict(mapping.arm),
        "sample_dt": float(sample_dt),
        "duration": duration,
        "n_trajectories": len(runs),
        "dtype": mapping.dtype,
        "samples_per_episode": spe,
        "mapping": mapping.to_dict(),
    }
    return write_database(
        samples,
        out,
        samples_per_episode=spe,
        sample_dt=float(sample_dt),
        trajectory_names=[r.name for r in runs],
        action_key="x_set",
        config=config,
        seed=None,
        overwrite=overwrite,
        extra={"import": info},
    )


def import_logs(
    paths: Sequence[Path],
    out: Path,
    mapping: Optional[ImportMapping] = None,
    *,
    resample: Optional[float] = None,
    segment: Optional[int] = None,
    samples_per_episode: Optional[int] = None,
    overwrite: bool = False,
    minari_id: Optional[str] = None,
    sample_dt: Optional[float] = None,
) -> Path:
    """Read, validate and write (see the module docstring); returns the database directory."""
    mapping = mapping or load_mapping()
    out = Path(out)
    if out.exists() and not overwrite:
        raise LogImportError(f"--out {out} exists; pass --overwrite to replace a database there")
    if resample is not None and not (isinstance(resample, (int, float)) and resample > 0):
        raise ConfigError(f"--resample must be a time step > 0 (s), got {resample!r}")
    if segment is not None and segment < 2:
        raise ConfigError(f"--segment must be an integer >= 2 (samples), got {segment}")
    if minari_id is not None and paths:
        raise ConfigError(
            f"give log files or --minari DATASET_ID, not both (got {len(paths)} file(s) and {minari_id!r})"
        )
    if minari_id is not None:
        runs, absent = minari_runs(minari_id, mapping, sample_dt)
        runs = _finish(runs, mapping, resample)
        sources = [f"minari:{minari_id}"]
    else:
        if not paths:
            raise ConfigError("give one or more log files (CSV, Parquet, HDF5) or --minari DATASET_ID")
        runs, absent = read_runs(paths, mapping, resample)
        sources = [str(Path(p).resolve()) for p in paths]
    dt = float(resample) if resample is not None else float(np.mean([np.diff(r.t).mean() for r in runs]))
    dt = float(f"{dt:.{SAMPLE_DT_DIGITS}g}")
    runs, dropped = segment_runs(runs, segment)
    try:
        return write_imported(
            runs,
            absent,
            dt,
            out,
            mapping,
            samples_per_episode=samples_per_episode,
            overwrite=overwrite,
            sources=sources,
            dropped=dropped,
            resample=resample,
        )
    except FileExistsError as exc:
        raise LogImportError(str(exc)) from exc


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"python -m {PROG}",
        description="Import a robot's logs (CSV, Parquet, HDF5 or a Minari dataset) as a trajectory database.",
    )
    p.add_argument(
        "logs",
        nargs="*",
        type=Path,
        help="log files (.csv, .parquet, .h5/.hdf5); one run each, or split by columns.run",
    )
    p.add_argument("--out", type=Path, required=True, help="database directory to write")
    p.add_argument(
        "--mapping", type=Path, default=None, help="YAML column/unit mapping (default conf/import/default.yaml)"
    )
    p.add_argument("--resample", type=float, default=None, metavar="DT", help="resample every run onto a grid of DT s")
    p.add_argument("--segment", type=int, default=None, metavar="N", help="cut runs into windows of N samples")
    p.add_argument("--samples-per-episode", type=int, default=None, help="transitions per episode (default: T - 1)")
    p.add_argument("--minari", default=None, metavar="DATASET_ID", help="read a Minari dataset instead of files")
    p.add_argument(
        "--sample-dt", type=float, default=None, help="sample time (s) of a Minari dataset without infos['t']"
    )
    p.add_argument(
        "--residual",
        action="store_true",
        help="the logs hold the residual MDP (offsets applied on top of the controller): write a residual log "
        "(mapping section residual; docs/data.md, 'Importing a residual log')",
    )
    p.add_argument(
        "--database",
        type=Path,
        default=None,
        metavar="DB",
        help="--residual: the trajectory database of the robot and controller that logged (its config is stored "
        "in the log, so that +experiment=offline_residual env.database=DB env.log=OUT accepts it)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing database at --out")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parser().parse_args(argv)
    residual = args.residual or args.database is not None
    try:
        path = _import_residual(args) if residual else _import_trajectories(args)
    except UserError as err:
        if args.debug or debug_requested():
            raise
        report_and_exit(PROG, err)
    meta = json.loads((path / "database.json").read_text())
    print(_residual_summary(path, meta) if residual else _trajectory_summary(path, meta))
    return 0


def _import_trajectories(args) -> Path:
    return import_logs(
        args.logs,
        args.out,
        load_mapping(args.mapping),
        resample=args.resample,
        segment=args.segment,
        samples_per_episode=args.samples_per_episode,
        overwrite=args.overwrite,
        minari_id=args.minari,
        sample_dt=args.sample_dt,
    )


def _import_residual(args) -> Path:
    from snake_rl.data.residual_import import import_residual_logs

    if not args.residual:
        raise ConfigError("--database goes with --residual (the robot a residual log was recorded on)")
    for flag, value in (("--minari", args.minari), ("--segment", args.segment), ("--sample-dt", args.sample_dt)):
        if value is not None:
            raise ConfigError(
                f"{flag} does not apply to --residual (a residual log is read from files; its episodes are "
                "residual.samples_per_episode transitions)"
            )
    return import_residual_logs(
        args.logs,
        args.out,
        load_mapping(args.mapping),
        database=args.database,
        resample=args.resample,
        samples_per_episode=args.samples_per_episode,
        overwrite=args.overwrite,
    )


def _trajectory_summary(path: Path, meta: dict) -> str:
    info = meta["extra"]["import"]
    absent = ", ".join(f"{k} (stored as {v})" for k, v in info["imputed"].items()) or "none"
    return (
        f"wrote {path}: {meta['n_trajectories']} run(s) x {meta['n_samples']} samples every {meta['sample_dt']:g} s; "
        f"absent from the logs: {absent}"
    )


def _residual_summary(path: Path, meta: dict) -> str:
    info = meta["extra"]["import"]
    return (
        f"wrote {path}: residual log of {meta['n_transitions']} transitions ({meta['n_episodes']} episodes of "
        f"{meta['samples_per_episode']} samples every {meta['sample_dt']:g} s, {meta['robot_time_s'] / 60:.3g} min "
        f"of robot time) on {len(meta['row_names'])} row(s); path ahead: {info['ahead']}; absent from the logs: "
        f"{', '.join(info['absent']) or 'none'}"
    )


__all__ = [
    "ImportMapping",
    "LogImportError",
    "load_mapping",
    "read_runs",
    "validate_run",
    "import_logs",
    "has_robot_model",
    "refuse_without_robot",
    "main",
]
