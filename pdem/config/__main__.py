"""``python -m pdem.config --markdown``: the reference of every job key (docs/jobs.md)."""

import sys

from .schema import schema_markdown

if "--markdown" in sys.argv:
    print(schema_markdown())
