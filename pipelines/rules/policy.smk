# Interaction manager: DAgger warm-up, DQN from DAgger's init_episode checkpoint (paper and alternative presets),
# DQN without warm-up (ablation). One job per training seed (wildcard), so seeds fan out.
POLICY_DIR = f"{MODELS}/policy"
DQN_PRESETS = ["paper", "alternative"]


rule dagger:
    input:
        tables=[TABLES["moves"], TABLES["tasks"]],
        splits=SESSION_SPLIT,
        simulator=SIMULATOR,
        config=stage_config("dagger"),
    output:
        directory(f"{POLICY_DIR}/dagger_s{{seed}}"),
    params:
        tables=lambda w, input: os.path.dirname(input.tables[0]),
    log:
        f"{LOGS}/dagger_s{{seed}}.log",
    benchmark:
        f"{LOGS}/benchmarks/dagger_s{{seed}}.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=15,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools train-policy --algo dagger --tables {params.tables}"
        " --splits {input.splits} --simulator {input.simulator} --config {input.config} --seed {wildcards.seed}"
        " --out {output} > {log} 2>&1"


rule dqn:
    input:
        init=f"{POLICY_DIR}/dagger_s{{seed}}",
        simulator=SIMULATOR,
        config=stage_config("dqn"),
    output:
        directory(f"{POLICY_DIR}/dqn_{{preset}}_s{{seed}}"),
    wildcard_constraints:
        preset="|".join(DQN_PRESETS),
    log:
        f"{LOGS}/dqn_{{preset}}_s{{seed}}.log",
    benchmark:
        f"{LOGS}/benchmarks/dqn_{{preset}}_s{{seed}}.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools train-policy --algo dqn --preset {wildcards.preset}"
        " --init {input.init} --simulator {input.simulator} --config {input.config}"
        " --seed {wildcards.seed} --out {output} > {log} 2>&1"


rule dqn_cold:
    input:
        simulator=SIMULATOR,
        config=stage_config("dqn"),
    output:
        directory(f"{POLICY_DIR}/dqn_cold_s{{seed}}"),
    log:
        f"{LOGS}/dqn_cold_s{{seed}}.log",
    benchmark:
        f"{LOGS}/benchmarks/dqn_cold_s{{seed}}.tsv",
    threads: 1
    conda:
        CONDA_ENV
    resources:
        mem_mb=2000,
        runtime=45,
    shell:
        "OMP_NUM_THREADS=1 corpus-tools train-policy --algo dqn --preset cold"
        " --simulator {input.simulator} --config {input.config} --seed {wildcards.seed}"
        " --out {output} > {log} 2>&1"


POLICIES = (
    expand(f"{POLICY_DIR}/dagger_s{{seed}}", seed=SEEDS)
    + expand(f"{POLICY_DIR}/dqn_{{preset}}_s{{seed}}", preset=DQN_PRESETS, seed=SEEDS)
    + expand(f"{POLICY_DIR}/dqn_cold_s{{seed}}", seed=SEEDS)
)
ALL_TARGETS += POLICIES
