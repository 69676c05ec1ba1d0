# Default pipeline config: the bundled synthetic fixture corpus (tiny, for CI and a quick look).
# Validated against pipelines/config/schema.yaml. Every stage section maps onto a documented
# dataclass in corpus_tools/ (the module named in the comment).
corpus: fixture                 # name of the output folders under data/processed/ and models/
raw_dir: data/raw/fixture       # folder of .eaf files (committed for the fixture)
synth: null                     # a real or committed corpus: no synthesis step
seeds: [0, 1, 2]                # training seeds of the policies (evaluation reports mean and 95 % CI)

# Scene inventory and tag sets (corpus_tools/core/config.py: Inventory). Override to bring another scene.
inventory:
  da_tags: [instruct, explain, check, align, query-yn, query-w, acknowledge, reply-y, reply-n, reply-w, clarify, ready]
  ho_actions: [open, close, take-out, show, hand-over, put-back]
  types: [cup, ball, bottle, plate, spoon]
  attributes: [red, blue, green, yellow, white]
  locations: [drawer, shelf, cabinet]
  synonyms: {cup: [mug], bottle: [flask], plate: [dish], shelf: [rack], cabinet: [cupboard]}

# Tier names (corpus_tools/core/config.py: TierNames); {speaker} is ELD or HEL.
tiers:
  utt: "{speaker}-utt"
  da: "{speaker}-da"
  ref: "{speaker}-ref"
  point: "{speaker}-point"
  ho: "{speaker}-ho"
  task: task
  speaker_labels: {ELD: ELD, HEL: HEL}   # how each role is written in the tier names

split:            # corpus_tools/corpus/split.py: SplitConfig; the one session split every stage holds out by
  seed: 0
  protocol: session     # DA rows: session (each row takes its session's split) | random (the paper's 80/10/10 of rows)

augment: {}       # corpus_tools/perception/augment.py: AugmentConfig (copies, per-augmenter p and rate)
train_da: {}      # corpus_tools/perception/train_da.py: DATrainConfig (backbone tiny | local ALBERT folder, epochs...)
extractor: {}     # corpus_tools/perception/extractor.py: ExtractorConfig
simulator: {}     # corpus_tools/simulator/bc_user.py: SimulatorConfig (hidden sizes, epochs, misunderstanding_ratio...)
fidelity:
  episodes: 300   # simulated dialogues per user model in the fidelity report
dagger: {}        # corpus_tools/policy/dagger.py: DAggerConfig (25 episodes of at most 25 turns, init_episode 10...)
dqn: {}           # corpus_tools/policy/dqn.py: DQNConfig overrides on top of the chosen preset
record:           # corpus_tools/evaluation/record.py: RecordConfig
  episodes: 20    # simulated episodes recorded to MCAP with the corpus expert playing HEL
evaluate: {}      # corpus_tools/evaluation/evaluate.py: EvalConfig (episodes, record_episodes...)

anvil:            # corpus_tools/corpus/anvil.py: Anvil track and attribute per layer (for .anvil files)
  utt: {track: "{speaker}.speech", attribute: text}
  da: {track: "{speaker}.speech", attribute: da}          # or a singleton track on the utterance track
  ref: {track: "{speaker}.speech", attribute: referent}
  point: {track: "{speaker}.pointing", attribute: target}
  ho: {track: "{speaker}.handling", attribute: action}
  task: {track: task, attribute: task}
  speaker_labels: {ELD: ELD, HEL: HEL}

study:            # corpus_tools/evaluation/study.py: StudyConfig
  first_trials: 3   # K: the learning phase (the seed's first three trials)
  alpha: 0.05       # Shapiro-Wilk level that picks the paired t-test or the Wilcoxon test
  confidence: 0.95  # of Cronbach's alpha's Feldt interval
simulated_study:  # evaluate --as-study: simulated subjects for the study rule
  subjects: 12
  trials: 10
