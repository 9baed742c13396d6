"""Job files: TOML -> frozen, validated dataclasses (the config layer).

The schema (`pdem.config.schema`) is the single source of truth for every job key: its
type, default, unit, allowed range and one-line description. `docs/jobs.md` is generated
from it (`python -m pdem.config --markdown`), validation reads it, and the effective
configuration (defaults filled in) is written back as TOML into every output.

- `schema`: the keys, the `Job` dataclasses, TOML output and the markdown reference;
- `values`: one value (type, range, choices) and the [[groups]] tables;
- `rules`: the rules between keys (no geometry needed);
- `load`: `load_job` / `build_job`, which report every problem of a job at once, each on
  one line naming the file, the key, the value and what was expected.

The checks that need the built specimen are in `pdem.run.validate`.
"""

from .load import build_job, default_job, load_job, parse_override, tomllib
from ..checks.job import cross_key_errors, mesh_file_errors, outline_errors
from .schema import GROUP_KEYS, SCHEMA, SECTION_CLASSES, Job, Key, dump_toml, schema_markdown
from .values import Group, check_groups, check_value

__all__ = ["GROUP_KEYS", "SCHEMA", "SECTION_CLASSES", "Group", "Job", "Key", "build_job", "check_groups",
           "check_value", "cross_key_errors", "default_job", "dump_toml", "load_job", "mesh_file_errors",
           "outline_errors", "parse_override", "schema_markdown", "tomllib"]
