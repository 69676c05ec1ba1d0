"""Write one stage's effective config file: the workflow's per-stage config writer.

The workflow gives every stage a config file of its own (the corpus sections `inventory`
and `tiers` plus that stage's sections, as JSON in --sections), so changing one stage's
parameters reruns only that stage and what depends on it. A shell command rather than
a Snakemake `run:` block: Snakemake spawns each `run:` job as a second Snakemake process
that parses the whole workflow again (seconds per job), while this one imports only the
config module.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from corpus_tools.core.config import write_stage_config
from corpus_tools.core.errors import InputError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sections", required=True, metavar="JSON",
                        help="the config sections as one JSON object (null sections are left out)")
    parser.add_argument("--log", type=Path, default=None, metavar="FILE", help="write a one-line summary here")


def run(args: argparse.Namespace) -> int:
    try:
        sections = json.loads(args.sections)
    except json.JSONDecodeError as exc:
        raise InputError("--sections", f"not JSON ({exc})") from None
    if not isinstance(sections, dict):
        raise InputError("--sections", "not a JSON object of config sections")
    write_stage_config(args.out, sections, args.log)
    return 0
