"""Make a recorded-run session from a folder of signal files whose names carry the controls.

Example, the mdw Vienna layout (``waveforms/model_<A-D>_<sample>/<date>/Fb_<N>_a_<m/s2>.wav``
with values x10 in the name, physics.md §8)::

    playmap import-runs waveforms --pattern 'Fb_{force_n}_a_{accel_m_s2}.wav' \\
        --scale-in-name 10 --set-value beta=0.0899 --set-value bow_speed_m_s=0.1 --out session

Pattern syntax
--------------
- ``{field}`` captures a number (``12``, ``1.15``, ``-3``, ``2e-1``) for a manifest column:
  ``force_n``, ``beta``, ``bow_speed_m_s``, ``accel_m_s2``, ``scale``, ``sample_rate_hz``.
- ``{field/10}`` divides the captured value by 10 (names that store "value x 10");
  ``--scale-in-name 10`` does the same for every field without its own divisor.
- ``*`` matches any characters within one path part, ``?`` one character, ``**/`` any number
  of folders (also none).
- A pattern without ``/`` is matched against file names at any depth below the folder; a
  pattern with ``/`` against the whole path relative to the folder. Files that do not match are
  ignored.

Output
------
``runs.csv`` in the new session folder, with ``file`` paths *relative to the session folder*
pointing at the original files (``../waveforms/...``): nothing is copied unless ``copy=True``,
which copies the files to ``signals/<same relative path>`` inside the session. The ``run_id`` is
the matched relative path without its suffix. Optional ``instrument.toml`` from ``f0_hz`` and
``z0_kg_s``. The session is read back and fully validated before the call returns; on any error
the new folder is removed, so nothing is left behind.
"""

from __future__ import annotations

import csv
import math
import os
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from playmap.errors import InputError
from playmap.io import session as session_io

#: Numeric manifest columns a pattern may capture.
PATTERN_FIELDS = ("force_n", "beta", "bow_speed_m_s", "accel_m_s2", "scale", "sample_rate_hz")
#: Columns that ``--set-value`` may fix.
FIXED_FIELDS = (*PATTERN_FIELDS, "signal")
_REQUIRED = ("force_n", "beta", "bow_speed_m_s")
_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_FIELD = re.compile(r"\{([^{}]*)\}")


@dataclass(frozen=True)
class FilePattern:
    """A compiled file-name pattern: its regex and, per field, the divisor of its value."""

    text: str
    regex: re.Pattern[str]
    divisors: Mapping[str, float]
    match_path: bool

    @property
    def fields(self) -> tuple[str, ...]:
        """Captured manifest columns, in pattern order."""
        return tuple(self.divisors)

    def values(self, relative: str) -> dict[str, float] | None:
        """Values captured from ``relative`` (posix path) divided by their divisors, or None."""
        target = relative if self.match_path else relative.rsplit("/", 1)[-1]
        m = self.regex.fullmatch(target)
        if m is None:
            return None
        return {f: float(m.group(f)) / self.divisors[f] for f in self.divisors}


def _glob_to_regex(text: str) -> str:
    out: list[str] = []
    i = 0
    while i < len(text):
        if text.startswith("**/", i):
            out.append(r"(?:[^/]+/)*")
            i += 3
        elif text.startswith("**", i):
            out.append(r".*")
            i += 2
        elif text[i] == "*":
            out.append(r"[^/]*")
            i += 1
        elif text[i] == "?":
            out.append(r"[^/]")
            i += 1
        else:
            out.append(re.escape(text[i]))
            i += 1
    return "".join(out)


def compile_pattern(pattern: str, *, scale_in_name: float = 1.0) -> FilePattern:
    """Compile a file-name pattern (syntax in the module docstring).

    Raises
    ------
    InputError
        Unknown or repeated field, bad divisor, no field at all, unbalanced braces.
    """
    if not pattern:
        raise InputError("--pattern", "must not be empty")
    if not (math.isfinite(scale_in_name) and scale_in_name > 0):
        raise InputError("--scale-in-name", f"must be a number > 0, got {scale_in_name!r}")
    stripped = _FIELD.sub("", pattern)
    if "{" in stripped or "}" in stripped:
        raise InputError("--pattern", f"unbalanced braces in {pattern!r}")
    parts: list[str] = []
    divisors: dict[str, float] = {}
    pos = 0
    for m in _FIELD.finditer(pattern):
        parts.append(_glob_to_regex(pattern[pos : m.start()]))
        spec = m.group(1).replace(" ", "")
        name, _, div_text = spec.partition("/")
        if name not in PATTERN_FIELDS:
            raise InputError(
                "--pattern",
                f"unknown field {{{m.group(1)}}} in {pattern!r}; "
                f"known: {', '.join(PATTERN_FIELDS)}",
            )
        if name in divisors:
            raise InputError("--pattern", f"field {{{name}}} appears twice in {pattern!r}")
        if div_text:
            try:
                div = float(div_text)
            except ValueError:
                div = math.nan
            if not (math.isfinite(div) and div > 0):
                raise InputError("--pattern", f"divisor in {{{m.group(1)}}} must be a number > 0")
        else:
            div = scale_in_name
        divisors[name] = div
        parts.append(f"(?P<{name}>{_NUMBER})")
        pos = m.end()
    parts.append(_glob_to_regex(pattern[pos:]))
    if not divisors:
        raise InputError("--pattern", f"{pattern!r} captures no value; use fields like {{force_n}}")
    return FilePattern(
        text=pattern,
        regex=re.compile("".join(parts)),
        divisors=divisors,
        match_path="/" in stripped,
    )


def parse_set_values(items: Sequence[str]) -> dict[str, str]:
    """Parse ``--set-value KEY=VALUE`` items; keys must be manifest columns."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise InputError("--set-value", f"{item!r} must look like KEY=VALUE")
        if key not in FIXED_FIELDS:
            raise InputError(
                "--set-value", f"unknown key {key!r}; known: {', '.join(FIXED_FIELDS)}"
            )
        if key in out:
            raise InputError("--set-value", f"{key} is given twice")
        if not value:
            raise InputError("--set-value", f"{key} has an empty value")
        out[key] = value
    return out


def _format(value: float) -> str:
    """A manifest cell that reads back as exactly ``value`` (whole numbers without ``.0``)."""
    v = float(value)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def import_runs(
    directory: str | Path,
    pattern: str,
    out: str | Path,
    *,
    set_values: Mapping[str, str | float] | None = None,
    scale_in_name: float = 1.0,
    copy: bool = False,
    f0_hz: float | None = None,
    z0_kg_s: float | None = None,
) -> Path:
    """Write a session folder ``out`` for the signal files under ``directory``.

    Parameters
    ----------
    directory
        Folder searched recursively for files that match ``pattern``.
    pattern
        File-name pattern with ``{field}`` / ``{field/divisor}`` captures (module docstring).
    out
        New session folder; it must not exist yet (an empty folder is accepted).
    set_values
        Fixed manifest values for every run (``beta``, ``bow_speed_m_s``, ...), for columns the
        pattern does not capture.
    scale_in_name
        Divisor for captured values without their own (10 where the name holds value x 10).
    copy
        Copy the signals into ``out/signals/`` instead of referring to them.
    f0_hz, z0_kg_s
        Written to ``out/instrument.toml`` when given.

    Returns
    -------
    pathlib.Path
        The ``runs.csv`` written.

    Raises
    ------
    InputError
        Unknown pattern field, missing folder, no file matched, a required value neither in
        the pattern nor fixed, a value given both ways, output already there, or any session
        rule broken by the result (nothing is left written).
    """
    src = Path(directory)
    dest = Path(out)
    compiled = compile_pattern(pattern, scale_in_name=scale_in_name)
    fixed = {k: str(v) for k, v in (set_values or {}).items()}
    for key in fixed:
        if key not in FIXED_FIELDS:
            raise InputError(
                "--set-value", f"unknown key {key!r}; known: {', '.join(FIXED_FIELDS)}"
            )
        if key in compiled.divisors:
            raise InputError(
                "--set-value", f"{key} is captured by the pattern and given as a fixed value"
            )
    missing = [c for c in _REQUIRED if c not in compiled.divisors and c not in fixed]
    if missing:
        raise InputError(
            "--set-value",
            f"no value for {', '.join(missing)}: capture it in --pattern or give "
            + " ".join(f"--set-value {c}=..." for c in missing),
        )
    for name, value in (("--f0-hz", f0_hz), ("--z0-kg-s", z0_kg_s)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(name, f"must be a number > 0, got {value!r}")
    if not src.is_dir():
        raise InputError(str(src), "folder of signal files does not exist")
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise InputError(str(dest), "output already exists; choose a new session folder")

    matches: list[tuple[str, Path, dict[str, float]]] = []
    for path in sorted(src.rglob("*")):
        if not path.is_file():
            continue
        relative = path.relative_to(src).as_posix()
        values = compiled.values(relative)
        if values is not None:
            matches.append((relative, path, values))
    if not matches:
        raise InputError(str(src), f"no file matches the pattern {pattern!r}")

    created = not dest.exists()
    dest.mkdir(parents=True, exist_ok=True)
    try:
        manifest = _write(dest, matches, compiled, fixed, copy, f0_hz, z0_kg_s)
        session_io.read_manifest(dest)
    except BaseException as exc:
        if created:
            shutil.rmtree(dest, ignore_errors=True)
        else:
            for child in dest.iterdir():
                shutil.rmtree(child) if child.is_dir() else child.unlink()
        if isinstance(exc, InputError) and exc.source == str(dest / session_io.MANIFEST):
            raise _from_inputs(exc, src, matches, fixed) from None
        raise
    return manifest


def _from_inputs(
    exc: InputError,
    src: Path,
    matches: Sequence[tuple[str, Path, dict[str, float]]],
    fixed: Mapping[str, str],
) -> InputError:
    """A bad cell of the manifest just written (and removed), told by where its value came
    from: a ``--set-value``, or the signal file whose name the pattern read it from."""
    found = re.match(r"row (\d+) \(line \d+\), column (\w+)", exc.location or "")
    if found is None:
        return exc
    row, column = int(found[1]), found[2]
    if column in fixed:
        return InputError(f"--set-value {column}", exc.rule)
    relative = matches[row - 1][0]
    return InputError(str(src / relative), exc.rule, "value read from the name by --pattern")


def _write(
    dest: Path,
    matches: Sequence[tuple[str, Path, dict[str, float]]],
    compiled: FilePattern,
    fixed: Mapping[str, str],
    copy: bool,
    f0_hz: float | None,
    z0_kg_s: float | None,
) -> Path:
    columns = ["run_id", "file", *compiled.fields, *(k for k in fixed if k not in compiled.fields)]
    manifest = dest / session_io.MANIFEST
    with manifest.open("w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for relative, path, values in matches:
            if copy:
                target = dest / "signals" / relative
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, target)
                file = target.relative_to(dest).as_posix()
            else:
                file = Path(os.path.relpath(path.resolve(), dest.resolve())).as_posix()
            run_id = relative.rsplit(".", 1)[0] if "." in relative.rsplit("/", 1)[-1] else relative
            row = {"run_id": run_id, "file": file}
            row.update({k: _format(v) for k, v in values.items()})
            row.update(fixed)
            writer.writerow([row[c] for c in columns])
    string = {k: v for k, v in (("f0_hz", f0_hz), ("z0_kg_s", z0_kg_s)) if v is not None}
    if string:
        lines = ["[string]", *(f"{k} = {float(v)!r}" for k, v in string.items())]
        (dest / session_io.INSTRUMENT).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return manifest
