"""Recorded-run sessions: ``runs.csv`` + optional ``instrument.toml`` + signal files.

The folder format is ``shared/spec/recorded-runs.md``. :func:`read_session` validates the
whole session before it returns: every manifest cell and every signal file (each signal is
decoded once and dropped, keeping only its length and rate, so memory stays small). Errors are
:class:`~playmap.errors.InputError` naming the file, the row and the rule. Rows are counted
as *data rows* from 1 (the header is not a row) and the file line is given too, e.g.
``row 3 (line 4)``.
"""

from __future__ import annotations

import csv
import math
import sys
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from playmap.config import MIN_DURATION_PERIODS, plain_number
from playmap.errors import InputError, PlaymapNote
from playmap.io import signals
from playmap.schema import MANIFEST_TO_STORE, MIN_SAMPLES_PER_PERIOD

MANIFEST = "runs.csv"
INSTRUMENT = "instrument.toml"

REQUIRED_COLUMNS = ("run_id", "file", "force_n", "beta", "bow_speed_m_s")
OPTIONAL_COLUMNS = ("accel_m_s2", "signal", "scale", "sample_rate_hz")
KNOWN_COLUMNS = REQUIRED_COLUMNS + OPTIONAL_COLUMNS

#: Signal kinds a run's file may hold (``signal`` column); the default is the first.
SIGNAL_KINDS = ("bridge_force",)


@dataclass(frozen=True)
class RecordedRun:
    """One bowing-machine take, as the manifest describes it (validated).

    Attributes
    ----------
    run_id
        Unique name of the run.
    file
        Signal file (session folder joined with the manifest's relative path).
    force_n, beta, bow_speed_m_s
        Bow normal force (N), bow position over vibrating length (1), held bow speed (m/s).
    accel_m_s2
        Bow acceleration from rest, m/s^2; NaN for a step start (empty cell).
    signal
        What the file holds (``bridge_force``, newtons after ``scale``).
    scale
        Factor from file sample values to newtons.
    sample_rate_hz
        The manifest's ``sample_rate_hz`` (None where the cell is empty or absent).
    metadata
        Cells of unknown columns, as text.
    row
        1-based data row of the run in ``runs.csv``.
    n_samples, signal_rate_hz
        Length and sample rate (Hz) found when the signal was validated.
    """

    run_id: str
    file: Path
    force_n: float
    beta: float
    bow_speed_m_s: float
    accel_m_s2: float = math.nan
    signal: str = SIGNAL_KINDS[0]
    scale: float = 1.0
    sample_rate_hz: float | None = None
    metadata: Mapping[str, str] = field(default_factory=dict, hash=False, compare=False)
    row: int = 0
    n_samples: int = 0
    signal_rate_hz: float = math.nan

    @property
    def step_start(self) -> bool:
        """True where the bow starts at full speed (no acceleration given)."""
        return math.isnan(self.accel_m_s2)

    @property
    def duration_s(self) -> float:
        """Signal length, s."""
        return self.n_samples / self.signal_rate_hz

    def load_signal(self) -> tuple[np.ndarray, float]:
        """Decode the signal file.

        Returns
        -------
        samples_n, sample_rate_hz
            float64 samples with ``scale`` applied (newtons for ``bridge_force``), and the
            sample rate, Hz.
        """
        return signals.read_signal(self.file, self.sample_rate_hz, scale=self.scale)


@dataclass(frozen=True)
class Session:
    """A validated recorded-run session.

    Attributes
    ----------
    path
        Session folder.
    runs
        The runs, in manifest order.
    f0_hz, z0_kg_s
        Nominal open-string fundamental (Hz) and transverse impedance (kg/s).
    instrument
        The whole parsed ``instrument.toml`` (empty without one), unknown keys included.
    """

    path: Path
    runs: tuple[RecordedRun, ...]
    f0_hz: float
    z0_kg_s: float
    instrument: Mapping[str, Any] = field(default_factory=dict, hash=False, compare=False)

    def __len__(self) -> int:
        return len(self.runs)

    def __iter__(self) -> Iterator[RecordedRun]:
        return iter(self.runs)

    def run(self, run_id: str) -> RecordedRun:
        """The run called ``run_id`` (KeyError if there is none)."""
        for r in self.runs:
            if r.run_id == run_id:
                return r
        raise KeyError(run_id)

    def files(self) -> list[Path]:
        """The files the session is read from (manifest, instrument file, signals): no
        output may overwrite one."""
        return [self.path / MANIFEST, self.path / INSTRUMENT, *(r.file for r in self.runs)]

    def control_values(self) -> dict[str, np.ndarray]:
        """Control values along ``run`` keyed by store coordinate name (``force``, ...)."""
        return {
            store: np.array([getattr(r, col) for r in self.runs], dtype=np.float64)
            for col, store in MANIFEST_TO_STORE.items()
        }


# --------------------------------------------------------------------------------------------
# runs.csv
# --------------------------------------------------------------------------------------------
def _number(text: str, *, source: str, where: str, column: str, rule: str, ok: Any) -> float:
    try:
        value = signals.parse_number(text)
    except ValueError:
        raise InputError(
            source, f"{column} must be a number, got {text[:40]!r}", f"{where}, column {column}"
        ) from None
    if not math.isfinite(value):
        raise InputError(
            source, f"{column} must be a finite number, got {text!r}", f"{where}, column {column}"
        )
    if not ok(value):
        raise InputError(source, f"{column} {rule}, got {value:g}", f"{where}, column {column}")
    return value


_RULES: dict[str, tuple[str, Any]] = {
    "force_n": ("must be > 0", lambda v: v > 0),
    "beta": ("must be 0 < beta < 0.5", lambda v: 0 < v < 0.5),
    "bow_speed_m_s": ("must be > 0", lambda v: v > 0),
    "accel_m_s2": ("must be > 0 (leave the cell empty for a step start)", lambda v: v > 0),
    "scale": ("must be non-zero", lambda v: v != 0),
    "sample_rate_hz": ("must be > 0", lambda v: v > 0),
}


def _signal_path(session: Path, text: str) -> Path:
    """The signal file a manifest names, relative to the session folder. A manifest written
    on Windows separates folders with backslashes (``signals\\day1\\r01.wav``): where the
    name as written is not a file and holds one, it is read with ``/`` instead (on POSIX a
    backslash is a legal file-name character, so the name as written is tried first)."""
    file = session / text
    if "\\" in text and not file.is_file():
        converted = session / text.replace("\\", "/")
        if converted.is_file():
            return converted
    return file


def _header_hint(header: list[str], missing: list[str]) -> str:
    """Why a header may lack required columns: another separator, or other letter case."""
    if len(header) == 1 and any(sep in header[0] for sep in ";\t"):
        sep = "semicolons" if ";" in header[0] else "tabs"
        return f"; the header is one column split by {sep}: runs.csv must be comma separated"
    by_lower = {name.lower(): name for name in header}
    near = [f"{by_lower[c]!r}" for c in missing if c in by_lower]
    if near:
        return f"; found {', '.join(near)}: column names are lower case, as listed"
    return ""


def _name_unnamed_columns(header: list[str]) -> list[str]:
    """The header with each empty column name replaced by ``unnamed_<k>`` (k: its 0-based
    column position), so the column is kept as metadata like any unknown one.

    pandas' ``to_csv()`` writes its index under an empty name and Excel leaves trailing
    ``,,,``; the spec has files from other tools accepted and unknown columns kept. The
    index may mean something to the user, so it is kept rather than dropped; metadata keys
    must be unique and non-empty, hence the generated name. Where the header already has a
    column of that name, ``_`` is appended until the name is free.
    """
    taken = set(header)
    named: list[str] = []
    for k, name in enumerate(header):
        if not name:
            name = f"unnamed_{k}"
            while name in taken:
                name += "_"
            taken.add(name)
        named.append(name)
    return named


def _read_rows(path: Path) -> tuple[list[str], list[tuple[int, int, list[str]]]]:
    """Header and ``(row, line, cells)`` of a manifest; blank lines are skipped."""
    source = str(path)
    if not path.is_file():
        raise InputError(source, "session manifest runs.csv does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(source, f"must be UTF-8 text ({exc.reason} at byte {exc.start})") from None
    reader = csv.reader(text.splitlines(keepends=True))
    header: list[str] | None = None
    rows: list[tuple[int, int, list[str]]] = []
    try:
        for cells in reader:
            if not any(c.strip() for c in cells):
                continue
            if header is None:
                header = [c.strip() for c in cells]
                continue
            rows.append((len(rows) + 1, reader.line_num, cells))
    except csv.Error as exc:
        raise InputError(source, f"is not valid CSV: {exc}", f"line {reader.line_num}") from None
    if header is None:
        raise InputError(source, "is empty; it needs a header row and one row per run")
    header = _name_unnamed_columns(header)
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise InputError(source, f"header repeats column {name!r}", "line 1")
        seen.add(name)
    missing = [c for c in REQUIRED_COLUMNS if c not in seen]
    if missing:
        raise InputError(
            source,
            f"missing required column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(required: {', '.join(REQUIRED_COLUMNS)}){_header_hint(header, missing)}",
            "header",
        )
    if not rows:
        raise InputError(source, "has a header but no runs")
    return header, rows


def _parse_run(
    session: Path, source: str, header: list[str], row: int, line: int, cells: list[str]
) -> RecordedRun:
    where = f"row {row} (line {line})"
    if len(cells) != len(header):
        raise InputError(
            source, f"has {len(cells)} cells but the header has {len(header)} columns", where
        )
    cell = {name: value.strip() for name, value in zip(header, cells, strict=True)}
    run_id = cell["run_id"]
    if not run_id:
        raise InputError(source, "run_id must not be empty", f"{where}, column run_id")
    if not cell["file"]:
        raise InputError(source, "file must not be empty", f"{where}, column file")

    values: dict[str, float] = {}
    for column in ("force_n", "beta", "bow_speed_m_s"):
        if not cell[column]:
            raise InputError(source, f"{column} must not be empty", f"{where}, column {column}")
        rule, ok = _RULES[column]
        values[column] = _number(
            cell[column], source=source, where=where, column=column, rule=rule, ok=ok
        )
    optional: dict[str, float | None] = {}
    for column in ("accel_m_s2", "scale", "sample_rate_hz"):
        text = cell.get(column, "")
        rule, ok = _RULES[column]
        optional[column] = (
            _number(text, source=source, where=where, column=column, rule=rule, ok=ok)
            if text
            else None
        )
    kind = cell.get("signal", "") or SIGNAL_KINDS[0]
    if kind not in SIGNAL_KINDS:
        raise InputError(
            source,
            f"unsupported signal kind {kind!r}; supported: {', '.join(SIGNAL_KINDS)}",
            f"{where}, column signal",
        )
    file = _signal_path(session, cell["file"])
    suffix = file.suffix.lower()
    if suffix not in signals.READERS:
        raise InputError(
            source,
            f"file {cell['file']!r} has an unknown signal type {suffix or '(no suffix)'!r}; "
            f"known: {', '.join(signals.supported_suffixes())}",
            f"{where}, column file",
        )
    if not file.is_file():
        raise InputError(
            source, f"file {cell['file']!r} does not exist (in {session})", f"{where}, column file"
        )
    rate = optional["sample_rate_hz"]
    if rate is None and signals.needs_sample_rate(file):
        raise InputError(
            source,
            f"sample_rate_hz is required for {suffix} signals ({cell['file']!r})",
            f"{where}, column sample_rate_hz",
        )
    accel = optional["accel_m_s2"]
    scale = optional["scale"]
    return RecordedRun(
        run_id=run_id,
        file=file,
        force_n=values["force_n"],
        beta=values["beta"],
        bow_speed_m_s=values["bow_speed_m_s"],
        accel_m_s2=math.nan if accel is None else accel,
        signal=kind,
        scale=1.0 if scale is None else scale,
        sample_rate_hz=rate,
        metadata={k: v for k, v in cell.items() if k not in KNOWN_COLUMNS},
        row=row,
    )


def read_manifest(
    path: str | Path, *, check_signals: bool = True, min_duration_s: float = signals.MIN_DURATION_S
) -> tuple[RecordedRun, ...]:
    """Read and validate a session's ``runs.csv`` (and, by default, every signal file).

    Parameters
    ----------
    path
        Session folder (or the ``runs.csv`` inside it).
    check_signals
        Decode every signal once to check it (decodes, 1-D, non-empty, finite, at least
        ``min_duration_s`` long); only its length and rate are kept.
    min_duration_s
        Shortest signal accepted, s (default :data:`playmap.io.signals.MIN_DURATION_S`).

    Raises
    ------
    InputError
        On the first broken rule, naming the file, the row and the rule.
    """
    p = Path(path)
    manifest = p if p.name == MANIFEST and p.is_file() else p / MANIFEST
    session = manifest.parent
    source = str(manifest)
    header, rows = _read_rows(manifest)
    runs: list[RecordedRun] = []
    first_row: dict[str, int] = {}
    for row, line, cells in rows:
        run = _parse_run(session, source, header, row, line, cells)
        if run.run_id in first_row:
            raise InputError(
                source,
                f"duplicate run_id {run.run_id!r} (first at row {first_row[run.run_id]})",
                f"row {row} (line {line}), column run_id",
            )
        first_row[run.run_id] = row
        if check_signals:
            try:
                info = signals.check_signal(
                    run.file, run.sample_rate_hz, scale=run.scale, min_duration_s=min_duration_s
                )
            except InputError as exc:
                raise InputError(
                    exc.source,
                    exc.rule if exc.location is None else f"{exc.location}: {exc.rule}",
                    f"{MANIFEST} row {row} (line {line}), run {run.run_id!r}",
                ) from None
            run = _with_info(run, info)
        runs.append(run)
    return tuple(runs)


def _with_info(run: RecordedRun, info: signals.SignalInfo) -> RecordedRun:
    from dataclasses import replace

    return replace(run, n_samples=info.n_samples, signal_rate_hz=info.sample_rate_hz)


# --------------------------------------------------------------------------------------------
# instrument.toml
# --------------------------------------------------------------------------------------------
def read_instrument(path: str | Path) -> dict[str, Any]:
    """Parse a session's ``instrument.toml`` (empty dict where there is none)."""
    p = Path(path)
    toml = p if p.suffix == ".toml" else p / INSTRUMENT
    if not toml.exists():
        return {}
    if not toml.is_file():
        raise InputError(str(toml), "must be a file (TOML)")
    try:
        return tomllib.loads(toml.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(str(toml), "must be UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(toml), f"invalid TOML: {exc}") from None


def _instrument_value(
    instrument: Mapping[str, Any], toml: Path, key: str, given: float | None, flag: str
) -> tuple[float, str | None]:
    """``key`` of ``[string]``: the caller's ``given`` value where there is one (an explicit
    value is not dropped), else the file's. Returns the value and a note where ``given``
    replaced a different value of the file (None otherwise)."""
    table = instrument.get("string", {})
    if not isinstance(table, Mapping):
        raise InputError(str(toml), "[string] must be a table", "string")
    in_file = table.get(key)
    option = f"{key} ({flag})"
    if given is not None:
        value, source, where = given, option, "argument"
    elif in_file is not None:
        value, source, where = in_file, str(toml), f"[string] {key}"
    elif not toml.exists():
        raise InputError(
            str(toml),
            f"does not exist, so {key} is not given: write it under [string] there "
            f"or pass {option}",
        )
    else:
        raise InputError(
            str(toml),
            f"{key} is not given: put it under [string] in {INSTRUMENT} or pass {option}",
            f"[string] {key}",
        )
    number = plain_number(value)  # a numpy scalar is a number; a bool is not
    if number is None:
        raise InputError(source, f"{key} must be a number, got {value!r}", where)
    if not (math.isfinite(number) and number > 0):
        raise InputError(source, f"{key} must be a finite number > 0, got {value!r}", where)
    note = None
    if given is not None and in_file is not None and in_file != number:
        note = f"{flag} {number:g} overrides {INSTRUMENT}'s string.{key} = {in_file!r}"
    return float(number), note


def _check_duration(run: RecordedRun, f0_hz: float, where: str) -> None:
    """Refuse a signal shorter than the larger of the two minimums, stating that one: the
    format's floor (:data:`playmap.io.signals.MIN_DURATION_S`) and the classifier's window
    (it judges the steady state on the last :data:`MIN_DURATION_PERIODS` periods of f0)."""
    window_s = MIN_DURATION_PERIODS / f0_hz
    need_s = max(signals.MIN_DURATION_S, window_s)
    if run.duration_s >= need_s:
        return
    lasts = f"signal lasts {run.duration_s * 1e3:.1f} ms"
    if window_s < signals.MIN_DURATION_S:
        rule = f"{lasts}; at least {signals.needed_ms(need_s)} ms is needed"
    else:
        rule = (
            f"{lasts}, {run.duration_s * f0_hz:.3g} periods of f0 = {f0_hz:g} Hz; the "
            f"classifier judges the steady state on the last {MIN_DURATION_PERIODS}, so at "
            f"least {signals.needed_ms(need_s)} ms is needed"
        )
    raise InputError(str(run.file), rule, where)


def read_session(
    path: str | Path, *, f0_hz: float | None = None, z0_kg_s: float | None = None
) -> Session:
    """Read and fully validate a recorded-run session folder.

    Parameters
    ----------
    path
        The session folder (holding ``runs.csv``, optionally ``instrument.toml``).
    f0_hz, z0_kg_s
        Nominal open-string fundamental (Hz) and impedance (kg/s). Where given they win over
        ``instrument.toml``'s (a :class:`~playmap.errors.PlaymapNote` warning says which
        different value they replaced); else the file must give them.

    Returns
    -------
    Session
        The runs in manifest order, each with its signal checked.

    Raises
    ------
    InputError
        Naming the file, the row (``row N (line L)``: N counts data rows from 1, L is the file
        line) and the rule, before any work is done.
    """
    folder = Path(path)
    if not folder.exists():
        raise InputError(str(folder), "session folder does not exist")
    if not folder.is_dir():
        raise InputError(str(folder), "must be a session folder holding runs.csv")
    if not (folder / "runs.csv").is_file():
        raise InputError(str(folder / "runs.csv"), "the session manifest runs.csv is missing")
    toml = folder / INSTRUMENT
    instrument = read_instrument(folder)
    f0, f0_note = _instrument_value(instrument, toml, "f0_hz", f0_hz, "--f0-hz")
    z0, z0_note = _instrument_value(instrument, toml, "z0_kg_s", z0_kg_s, "--z0-kg-s")
    runs = read_manifest(folder, min_duration_s=0.0)  # checked below, against f0 too
    for run in runs:
        where = f"{MANIFEST} row {run.row}, run {run.run_id!r}"
        per_period = run.signal_rate_hz / f0
        if per_period < MIN_SAMPLES_PER_PERIOD:
            raise InputError(
                str(run.file),
                f"sample rate {run.signal_rate_hz:g} Hz gives {per_period:.2g} samples per "
                f"period of f0 = {f0:g} Hz; classifying needs at least "
                f"{MIN_SAMPLES_PER_PERIOD}",
                where,
            )
        _check_duration(run, f0, where)
    for note in (f0_note, z0_note):  # only once the whole session is known to be good
        if note is not None:
            warnings.warn(note, PlaymapNote, stacklevel=2)
    return Session(path=folder, runs=runs, f0_hz=f0, z0_kg_s=z0, instrument=instrument)
