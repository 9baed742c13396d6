"""Job files and dictionaries into validated `Job`s, every problem reported at once.

`load_job` reads a TOML file, `build_job` validates a dictionary (plus ``section.key=value``
overrides): unknown sections and keys (with a suggestion), wrong types and ranges
(`pdem.config.values`), then the rules between keys (`pdem.checks.job`). Errors are
collected, not raised one by one, each on one line naming the file, the key, the value and
what was expected.
"""

from __future__ import annotations

import difflib
import os
import re
from typing import Any

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

from ..errors import InputError
from ..checks.job import cross_key_errors, gauge_errors, resolved_generator
from .schema import SCHEMA, SECTION_CLASSES, Job
from .values import check_groups, check_value, describe_value


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse a ``section.key=value`` override; the value is read as TOML, else as a string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise InputError(f"--set {text}: expected section.key=value")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return section.strip(), key.strip(), value


def _did_you_mean(name: str, section: str | None) -> str:
    """'; did you mean ...?' for a misspelt key or section, or a key put in the wrong section."""
    if section is None:
        close = difflib.get_close_matches(name, list(SCHEMA), n=1)
        home = [s for s, keys in SCHEMA.items() if any(k.name == name for k in keys)]
        return f"; did you mean [{close[0]}]?" if close else (f"; did you mean [{home[0]}] {name}?" if home else "")
    home = [s for s, keys in SCHEMA.items() if s != section and any(k.name == name for k in keys)]
    if home:
        return f"; did you mean [{home[0]}] {name}?"
    close = difflib.get_close_matches(name, [k.name for k in SCHEMA[section]], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def build_job(data: dict, source: str = "<dict>", base_dir: str = ".", overrides=(), check_files: bool = False,
              given=None) -> Job:
    """Validate a job dictionary (plus ``section.key=value`` overrides) into a `Job`.

    Raises `InputError` listing every problem: unknown sections and keys (with a
    suggestion), wrong types, values out of range, and the cross-key rules of
    `pdem.checks.job.cross_key_errors`. A key set by an override is reported as
    ``<source> (--set): [section] key ...``. ``check_files``: also check that a mesh file
    exists (`load_job` does; a dictionary may describe a job to be run elsewhere).
    ``given``: the (section, key) pairs the user set, for the rules that only apply to
    keys set on purpose (default: every key in ``data`` and the overrides). A saved
    effective job has every default filled in: `pdem resume` passes the keys its
    overrides set, so that a checkpoint `pdem run` wrote always resumes."""
    errors: list[str] = []
    data = {s: dict(v) if isinstance(v, dict) else v for s, v in data.items()}
    from_set = set()
    for text in overrides:
        try:
            section, key, value = parse_override(text)
        except InputError as exc:
            errors += exc.messages
            continue
        data.setdefault(section, {})
        if isinstance(data[section], dict):
            data[section][key] = value
            from_set.add((section, key))

    def where(section, key=None):
        by_set = (section, key) in from_set if key is not None else any(s == section for s, _ in from_set)
        return f"{source}{' (--set)' if by_set else ''}: [{section}]" + (f" {key}" if key is not None else "")

    groups, groups_ok = (), True
    if "groups" in data:
        raw = data.pop("groups")
        if any(s == "groups" for s, _ in from_set):
            errors.append(f"{source} (--set): groups: [[groups]] tables are set in the job file, not with --set")
            groups_ok = False
        else:
            n_errors = len(errors)
            groups = check_groups(raw, source, errors)
            groups_ok = len(errors) == n_errors
    for section in data:
        if section not in SCHEMA:
            if isinstance(data[section], dict):
                errors.append(f"{where(section)}: unknown section{_did_you_mean(section, None)} "
                              f"(expected one of {', '.join(SCHEMA)})")
            else:
                errors.append(f"{source}: {section} = {describe_value(data[section])}: a key outside any section"
                              f"{_did_you_mean(section, None)} (sections: {', '.join(SCHEMA)})")
        elif not isinstance(data[section], dict):
            errors.append(f"{source}: {section} = {describe_value(data[section])}: expected a [{section}] table")
    sections = {}
    bad = set()
    for name, keys in SCHEMA.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            table = {}
        known = {k.name for k in keys}
        for k in table:
            if k not in known:
                errors.append(f"{where(name, k)}: unknown key{_did_you_mean(k, name)} "
                              f"(known keys: {', '.join(sorted(known))})")
        values = {}
        for key in keys:
            if key.name in table:
                v, err = check_value(key, table[key.name], where(name, key.name))
                if err:
                    errors.append(err)
                    bad.add((name, key.name))
                    v = key.default
            else:
                v = key.default
            if isinstance(v, list):
                v = tuple(v)
            values[key.name] = v
        sections[name] = values
    if given is None:
        given_keys = frozenset((s, k) for s, v in data.items() if isinstance(v, dict) for k in v)
    else:
        given_keys = frozenset(given) | frozenset(from_set)
    errors += cross_key_errors(sections, where, given_keys, base_dir if check_files else None, bad)
    errors += gauge_errors(sections, groups, where, bad, groups_ok)
    if errors:
        raise InputError(errors)
    sections["specimen"]["generator"] = resolved_generator(sections)  # "auto" made concrete
    built = {name: SECTION_CLASSES[name](**vals) for name, vals in sections.items()}
    return Job(**built, source=source, base_dir=base_dir, groups=groups)


def load_job(path: str, overrides=()) -> Job:
    """Read and validate a TOML job file. Raises `InputError` listing every problem."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: no such job file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a TOML job file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(_toml_error(path, str(exc))) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None
    return build_job(data, source=path, base_dir=os.path.dirname(os.path.abspath(path)), overrides=overrides,
                     check_files=True)


def _toml_error(path: str, text: str) -> str:
    """'path: line L, column C: not valid TOML: what' from tomllib's '<what> (at line L, column C)'."""
    m = re.fullmatch(r"(.*) \(at line (\d+), column (\d+)\)", text, re.S)
    if m is None:
        return f"{path}: not valid TOML: {text}"
    return f"{path}: line {m.group(2)}, column {m.group(3)}: not valid TOML: {m.group(1)}"


def default_job(overrides=()) -> Job:
    return build_job({}, overrides=overrides)
