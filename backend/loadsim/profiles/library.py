"""Reading profile files (YAML or JSON) and the shipped profile library."""

import csv
import json
import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.profiles.schema import Profile

__all__ = ["FMU_DIRS_ENV", "PROFILES_DIR_ENV", "PROFILE_SUFFIXES", "fmu_dirs", "fmu_path", "list_profiles", "load_profile", "profiles_dir"]

PROFILES_DIR_ENV = "LOADSIM_PROFILES_DIR"
#: Directories beside the library that FMUs may be loaded from, comma separated (an admin's setting).
FMU_DIRS_ENV = "LOADSIM_FMU_DIRS"
PROFILE_SUFFIXES = (".yaml", ".yml", ".json")
#: Folders of the library that hold other documents than profiles.
_NOT_PROFILES = ("benches", "plans", "campaigns")
_CHANNELS = ("reference", "test_article")


def profiles_dir() -> Path:
    """The shipped profile library: ``$LOADSIM_PROFILES_DIR`` if set, else the repository's ``profiles/``."""
    override = os.environ.get(PROFILES_DIR_ENV)
    if override:
        return Path(override).expanduser()
    return Path(__file__).resolve().parents[3] / "profiles"


def fmu_dirs() -> tuple[Path, ...]:
    """The directories an FMU may be loaded from, resolved: the profile library and those of
    ``$LOADSIM_FMU_DIRS`` (``loadsim serve --fmu-dirs``). An FMU is native code that the server and
    the worker run with their own privileges, so no operator may name just any file."""
    extra = [part.strip() for part in os.environ.get(FMU_DIRS_ENV, "").split(",") if part.strip()]
    return tuple(Path(directory).expanduser().resolve() for directory in (profiles_dir(), *extra))


def fmu_path(path: str) -> Path:
    """The FMU file ``path`` names (absolute, or relative to the library), resolved with its
    symbolic links; ValueError saying why when it lies outside :func:`fmu_dirs` (a ``..`` or a
    link that leads out counts as outside)."""
    given = Path(path).expanduser()
    resolved = (given if given.is_absolute() else profiles_dir() / given).resolve()
    if not any(resolved.is_relative_to(directory) for directory in fmu_dirs()):
        raise ValueError(
            f"{path} lies outside the directories FMUs may be loaded from (the profile library and ${FMU_DIRS_ENV}, "
            "which an admin sets): an FMU runs native code with the console's privileges"
        )
    return resolved


def load_profile(path: str | os.PathLike[str]) -> Profile:
    """Read and validate one profile file.

    Parameters
    ----------
    path : str or path-like
        A ``.yaml``, ``.yml`` or ``.json`` file. A ``table`` segment may give
        ``file: name.csv`` (relative to the profile file; header row, then
        ``time_s,value`` rows) instead of ``points``.

    Returns
    -------
    Profile

    Raises
    ------
    ConfigError
        One line starting with the file name, e.g.
        ``chirp.yaml: reference.0.end_hz: Input should be less than or equal to 200``.
    """
    path = Path(path)
    try:
        data = _inline_table_files(_read_document(path), path.parent)
        return Profile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path.name}: {describe_validation_error(exc)}") from exc
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from exc


def list_profiles(directory: str | os.PathLike[str] | None = None) -> list[tuple[str, Profile]]:
    """Load every profile under a directory, recursively, skipping its ``benches/``, ``plans/`` and ``campaigns/`` folders.

    Parameters
    ----------
    directory : str or path-like, optional
        Library root; defaults to :func:`profiles_dir`.

    Returns
    -------
    list of (str, Profile)
        Sorted by key, the path relative to the root without its extension,
        e.g. ``thesis/force-tracking-chirp``.

    Raises
    ------
    ConfigError
        If the directory does not exist, a file is invalid or two files share a key.
    """
    root = Path(directory) if directory is not None else profiles_dir()
    if not root.is_dir():
        raise ConfigError(f"{root}: profile directory not found")
    profiles: dict[str, Profile] = {}
    for path in sorted(root.rglob("*")):
        relative = path.relative_to(root)
        if relative.parts[0] in _NOT_PROFILES or path.suffix.lower() not in PROFILE_SUFFIXES or not path.is_file():
            continue
        key = relative.with_suffix("").as_posix()
        if key in profiles:
            raise ConfigError(f"{relative}: another file already defines profile {key!r}")
        profiles[key] = load_profile(path)
    return sorted(profiles.items())


def _read_document(path: Path) -> dict[str, Any]:
    suffix = path.suffix.lower()
    if suffix not in PROFILE_SUFFIXES:
        raise ConfigError(f"unsupported file type {suffix or '(none)'!r}; use {', '.join(PROFILE_SUFFIXES)}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the file: {_reason(exc)}") from exc
    try:
        data = json.loads(text) if suffix == ".json" else yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"invalid YAML: {_yaml_reason(exc)}") from exc
    if not isinstance(data, dict):
        raise ConfigError("expected a mapping of profile fields at the top level")
    return data


def _inline_table_files(data: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    """Replace ``file:`` in table segments by the ``points`` read from the CSV."""
    result = dict(data)
    for channel in _CHANNELS:
        segments = data.get(channel)
        if not isinstance(segments, list):
            continue
        result[channel] = [
            _inline_table_file(segment, base_dir, f"{channel}.{index}")
            if isinstance(segment, dict) and segment.get("type") == "table" and "file" in segment
            else segment
            for index, segment in enumerate(segments)
        ]
    return result


def _inline_table_file(segment: dict[str, Any], base_dir: Path, where: str) -> dict[str, Any]:
    file_name = segment["file"]
    if "points" in segment:
        raise ConfigError(f"{where}: give either points or file, not both")
    if not isinstance(file_name, str) or not file_name:
        raise ConfigError(f"{where}.file: expected the name of a CSV file")
    points = _read_table_csv(base_dir / file_name, f"{where}.file")
    return {**{key: value for key, value in segment.items() if key != "file"}, "points": points}


def _read_table_csv(path: Path, where: str) -> list[tuple[float, float]]:
    """Rows of a two-column CSV (header row, then time_s,value) as (time_s, value) tuples."""
    try:
        with path.open(newline="", encoding="utf-8") as stream:
            reader = csv.reader(stream)
            rows = [(reader.line_num, row) for row in reader if any(cell.strip() for cell in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"{where}: cannot read {path.name}: {_reason(exc)}") from exc
    if not rows or _numbers(rows[0][1]) is not None:
        raise ConfigError(f"{where}: {path.name} must start with a header row (time_s,value)")
    points = []
    for line_number, row in rows[1:]:
        point = _numbers(row)
        if point is None:
            raise ConfigError(f"{where}: {path.name} line {line_number}: expected time_s,value, got {','.join(row)!r}")
        points.append(point)
    return points


def _numbers(row: list[str]) -> tuple[float, float] | None:
    """The row as two floats, or None if it is not two numbers."""
    if len(row) != 2:
        return None
    try:
        return float(row[0]), float(row[1])
    except ValueError:
        return None


def _reason(exc: Exception) -> str:
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)


def _yaml_reason(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(exc).split())
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
