$schema: "https://json-schema.org/draft/2020-12/schema"
description: corpus-tools pipeline config
type: object
required: [corpus, raw_dir, seeds]
additionalProperties: false
properties:
  corpus:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    maxLength: 100
    description: output folder name (one path component; not "." or "..", no leading dot)
  raw_dir: {type: string, minLength: 1}
  synth:
    description: null for a real/committed corpus; otherwise the synthetic corpus to generate into raw_dir
    oneOf:
      - type: "null"
      - type: object
        required: [preset]
        additionalProperties: false
        properties:
          preset: {type: string, enum: [fixture, paper]}
          seed: {type: integer, minimum: 0, default: 0}
  seeds:
    type: array
    minItems: 1
    uniqueItems: true
    description: distinct training seeds (a repeated seed would count one run twice in the intervals)
    items: {type: integer, minimum: 0}
  inventory: {type: object}
  tiers: {type: object}
  split:
    type: object
    default: {}
    additionalProperties: false
    properties:
      seed: {type: integer, minimum: 0, default: 0}
      protocol: {type: string, enum: [session, random], default: session}
      val: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.1}
      test: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.1}
  augment: {type: object, default: {}, description: "AugmentConfig fields (corpus_tools/perception/augment.py)"}
  train_da: {type: object, default: {}, description: "DATrainConfig fields (corpus_tools/perception/train_da.py)"}
  extractor: {type: object, default: {}, description: "ExtractorConfig fields (corpus_tools/perception/extractor.py)"}
  simulator: {type: object, default: {}, description: "SimulatorConfig fields (corpus_tools/simulator/bc_user.py)"}
  fidelity:
    type: object
    default: {episodes: 300}
    additionalProperties: false
    properties:
      episodes: {type: integer, minimum: 1, default: 300}
      seed: {type: integer, minimum: 0, default: 0}
  dagger: {type: object, default: {}, description: "DAggerConfig fields (corpus_tools/policy/dagger.py)"}
  dqn: {type: object, default: {}, description: "DQNConfig overrides (corpus_tools/policy/dqn.py)"}
  record:
    type: object
    default: {episodes: 20}
    additionalProperties: false
    properties:
      episodes: {type: integer, minimum: 1, default: 20}
      seed: {type: integer, minimum: 0, default: 0}
      noise: {type: string, enum: [none, user-study], default: user-study}
      max_turns: {type: [integer, "null"], minimum: 1, default: null}
  evaluate: {type: object, default: {}, description: "EvalConfig fields (corpus_tools/evaluation/evaluate.py)"}
  anvil: {type: object, description: "AnvilMapping: Anvil track/attribute per layer (corpus_tools/corpus/anvil.py)"}
  study: {type: object, default: {}, description: "StudyConfig fields (corpus_tools/evaluation/study.py)"}
  simulated_study:
    type: object
    default: {subjects: 12, trials: 10}
    properties:
      subjects: {type: integer, minimum: 2, default: 12}
      trials: {type: integer, minimum: 2, default: 10}
