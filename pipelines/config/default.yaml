# Default pipeline config: the bundled synthetic fixture corpus (tiny, for CI and a quick look).
# Validated against pipelines/config/schema.yaml, which lists every section and key. A stage section
# sets only what differs from its config class's defaults (`corpus-tools <stage> --help` shows them).
corpus: fixture                 # name of the output folders under data/processed/ and models/
raw_dir: data/raw/fixture       # folder of .eaf files (committed for the fixture)
synth: null                     # a real or committed corpus: no synthesis step
seeds: [0, 1, 2]                # training seeds of the policies (evaluation reports mean and 95 % CI)

# The fixture corpus's scene inventory and tag sets (corpus_tools/core/config.py: Inventory), its tier
# names (TierNames; {speaker} is ELD or HEL) and Anvil tracks (corpus_tools/corpus/anvil.py): what its
# annotation files use. Another corpus brings its own.
inventory:
  da_tags: [instruct, explain, check, align, query-yn, query-w, acknowledge, reply-y, reply-n, reply-w, clarify, ready]
  ho_actions: [open, close, take-out, show, hand-over, put-back]
  types: [cup, ball, bottle, plate, spoon]
  attributes: [red, blue, green, yellow, white]
  locations: [drawer, shelf, cabinet]
  synonyms: {cup: [mug], bottle: [flask], plate: [dish], shelf: [rack], cabinet: [cupboard]}

tiers:
  utt: "{speaker}-utt"
  da: "{speaker}-da"
  ref: "{speaker}-ref"
  point: "{speaker}-point"
  ho: "{speaker}-ho"
  task: task
  speaker_labels: {ELD: ELD, HEL: HEL}

anvil:
  utt: {track: "{speaker}.speech", attribute: text}
  da: {track: "{speaker}.speech", attribute: da}          # or a singleton track on the utterance track
  ref: {track: "{speaker}.speech", attribute: referent}
  point: {track: "{speaker}.pointing", attribute: target}
  ho: {track: "{speaker}.handling", attribute: action}
  task: {track: task, attribute: task}
  speaker_labels: {ELD: ELD, HEL: HEL}

# Smaller than their defaults, so the fixture pipeline stays quick (a smoke run of the whole chain;
# paper.yaml sets these keys to null, which restores the defaults and the DQN presets' own values).
dagger:
  episodes: 12          # DAgger iterations (the DQN warm start is iteration init_episode = 10)
dqn:
  episodes: 2000        # every preset (their own: paper 6,000, alternative 15,000, cold 10,000)
  eps_decay_episodes: 1000
fidelity:
  episodes: 300   # simulated dialogues per user model in the fidelity report
record:
  episodes: 20    # simulated episodes recorded to MCAP with the corpus expert playing HEL
evaluate:
  episodes: 300   # evaluation episodes per run and condition (default 1,000)
