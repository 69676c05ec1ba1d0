# Anvil as an annotator wrote it: Elder/Helper track groups, H-O split over Action and Target.
anvil:
  utt: {track: "{speaker}.words", attribute: transcript}
  da: {track: "{speaker}.words", attribute: act}
  ref: {track: "{speaker}.words", attribute: referent}
  point: {track: "{speaker}.pointing", attribute: target}
  ho: {track: "{speaker}.HO", attribute: "{Action} {Target}"}
  task: {track: episodes, attribute: task}
  speaker_labels: {ELD: Elder, HEL: Helper}
