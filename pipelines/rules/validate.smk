# Strict config validation before any job is scheduled: every config file read with duplicate
# keys refused, command-line seeds read as integers, the schema made from the stage config classes
# (unknown keys, types, a safe corpus name, distinct seeds), every section built by its class (the
# value checks a stage makes), and a raw_dir that holds annotations unless a synthetic corpus is
# generated into it. A failure is one line on stderr and exit status 2, as with `corpus-tools`.
import sys
from pathlib import Path

from corpus_tools.core.config import load_yaml
from corpus_tools.core.errors import InputError
from corpus_tools.core.schema import check_pipeline_config


def command_line_seeds(seeds):
    """`--config seeds=[0,1,2,3]` arrives as strings (Snakemake reads nested command-line values
    with YAML's BaseLoader): decimal strings become the integers they spell, anything else is
    left for the schema to refuse."""
    if isinstance(seeds, list):
        return [int(s) if isinstance(s, str) and s.isascii() and s.isdecimal() else s for s in seeds]
    return seeds


try:
    for path in workflow.configfiles:
        load_yaml(path)  # YAML itself keeps the last of two equal keys silently
    config["seeds"] = command_line_seeds(config.get("seeds"))
    check_pipeline_config(config, Path(workflow.current_basedir) / ".." / "config" / "schema.yaml")
    raw = Path(config["raw_dir"])
    if not config.get("synth") and not any(raw.glob("*.eaf")) and not any(raw.glob("*.anvil")):
        raise InputError(raw, "raw_dir holds no .eaf or .anvil files (give the folder of the annotations, "
                              "or a synth: section to generate a corpus)")
except InputError as exc:
    print(f"config error: {exc}", file=sys.stderr)
    sys.exit(2)
