# Strict config validation before any job is scheduled: every config file read with duplicate
# keys refused, command-line seeds read as integers, the schema (unknown keys, types, a safe
# corpus name, distinct seeds), and a raw_dir that holds annotations unless a synthetic corpus
# is generated into it.
from pathlib import Path

from snakemake.utils import validate


def check_config_files(paths):
    """Read each config file strictly (YAML itself keeps the last of two equal keys silently)."""
    from corpus_tools.core.config import load_yaml
    from corpus_tools.core.errors import InputError

    for path in paths:
        try:
            load_yaml(path)
        except InputError as exc:
            raise ValueError(f"config error: {exc}") from None


def command_line_seeds(seeds):
    """`--config seeds=[0,1,2,3]` arrives as strings (Snakemake reads nested command-line values
    with YAML's BaseLoader): decimal strings become the integers they spell, anything else is
    left for the schema to refuse."""
    if isinstance(seeds, list):
        return [int(s) if isinstance(s, str) and s.isascii() and s.isdecimal() else s for s in seeds]
    return seeds


check_config_files(workflow.configfiles)
config["seeds"] = command_line_seeds(config.get("seeds"))
validate(config, "../config/schema.yaml")
if not config.get("synth") and not list(Path(config["raw_dir"]).glob("*.eaf")):
    raise ValueError(
        f"config error: raw_dir {config['raw_dir']!r} holds no .eaf files "
        "(give the folder of the annotations, or a synth: section to generate a corpus)"
    )
