# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm).
#   pip install -e ".[slurm]"
#   snakemake --profile pipelines/profiles/slurm --configfile pipelines/config/paper.yaml
# Each rule declares threads, mem_mb and runtime (minutes); they become sbatch requests.
# Set your account and partition below (a --default-resources on the command line would replace
# this whole block, cpus_per_task included).
executor: slurm
jobs: 64
latency-wait: 60
retries: 1
rerun-incomplete: true
printshellcmds: true
default-resources:
  # slurm_account: myaccount     # uncomment and set
  # slurm_partition: cpu         # uncomment and set
  mem_mb: 2000
  runtime: 30
  cpus_per_task: 1
# Heavier stages get more; seeds (and sweeps) are wildcards, so they fan out as separate jobs.
set-resources:
  train_da:
    mem_mb: 8000
    runtime: 60
  dqn:
    runtime: 60
  dqn_cold:
    runtime: 90
set-threads:
  train_da: 1
