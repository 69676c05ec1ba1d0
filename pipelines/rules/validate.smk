# Strict config validation before any job is scheduled: every config file read with duplicate
# keys refused, the schema (unknown keys, types, a safe corpus name, distinct seeds), and a
# raw_dir that holds annotations unless a synthetic corpus is generated into it.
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


check_config_files(workflow.configfiles)
validate(config, "../config/schema.yaml")
if not config.get("synth") and not list(Path(config["raw_dir"]).glob("*.eaf")):
    raise ValueError(
        f"config error: raw_dir {config['raw_dir']!r} holds no .eaf files "
        "(give the folder of the annotations, or a synth: section to generate a corpus)"
    )
