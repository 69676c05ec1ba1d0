# corpus-tools workflow: annotations -> tables -> perception -> simulator -> policies -> evaluation.
# Thin by design: config, validation, includes, `rule all`. Every rule calls one `corpus-tools` stage.
from snakemake.utils import min_version

min_version("9.0")

configfile: "pipelines/config/default.yaml"
report: "pipelines/report/workflow.rst"


include: "pipelines/rules/validate.smk"

CORPUS = config["corpus"]
RAW = config["raw_dir"]
PROC = f"data/processed/{CORPUS}"
MODELS = f"models/{CORPUS}"
RESULTS = f"results/{CORPUS}"
LOGS = f"logs/{CORPUS}"
SEEDS = config["seeds"]

include: "pipelines/rules/common.smk"
include: "pipelines/rules/stage_config.smk"
include: "pipelines/rules/synth.smk"
include: "pipelines/rules/parse.smk"
include: "pipelines/rules/perception.smk"
include: "pipelines/rules/simulator.smk"
include: "pipelines/rules/policy.smk"
include: "pipelines/rules/record.smk"
include: "pipelines/rules/evaluate.smk"
include: "pipelines/rules/study.smk"
include: "pipelines/rules/timings.smk"


rule all:
    input:
        ALL_TARGETS,
        TIMINGS,
