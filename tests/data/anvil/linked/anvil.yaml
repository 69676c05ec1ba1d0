anvil:
  da: {track: "{speaker}.acts", attribute: da}
  ref: {track: "{speaker}.acts", attribute: referent}
