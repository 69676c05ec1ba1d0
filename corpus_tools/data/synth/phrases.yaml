# Phrase banks of the synthetic Find-task corpus, read by corpus_tools/corpus/synth/bank.py.
#
# banks:    lists the dialogue model draws from. An item is a template, or a phrase
#           [template, act] / [template, [initiative act, answering act]] whose act the context
#           decides (docs/ANNOTATION.md, "Acts decided by context"). Templates are a small grammar:
#           [a|b|c] picks one alternative ([a|] is optional, groups nest), {slot} is filled by the
#           dialogue model (synth/talk.py: expand).
#           {extends: BANK, add: [...]} is BANK's items followed by more.
# lexicons: word -> its variants (lists, or {extends, add} as above).
# ood:      the held-out style's phrase families, by the name of the home bank each replaces.
#
# Order matters: seeded draws index into these lists, so reordering, adding or removing an item
# changes every corpus generated after it (regenerate data/raw/fixture and commit it).
# Every string is quoted, so YAML never reads "yes" or "no" as a boolean.

banks:
  # Short forms every speaker uses for readiness, receipt and yes-answers alike: the act is decided
  # by the context (docs/ANNOTATION.md, "Acts decided by context"), not by the words.
  SHORT_YES:
    ["okay", "alright", "right", "yeah", "yes", "mhm", "uh-huh", "sure", "good", "fine", "okay then",
     "right then", "alright then", "yep", "okay good", "yes okay", "oh okay", "okay yeah"]
  ELD_READY:
    extends: SHORT_YES
    add:
      ["okay so", "so", "now", "okay now", "next", "okay um", "well okay", "and now", "right so",
       "okay next one", "now then", "oh now", "okay let's see"]
  ELD_POLITE:
    ["please", "for me", "please dear", "if you would", "for me please", "would you", "love"]
  # Things in the home outside the inventory (landmarks, off-task talk, narrative).
  THINGS:
    ["the kettle", "the toaster", "the biscuit tin", "the sugar", "the tea bags", "the jam jar",
     "the bread bin", "the radio", "the fruit bowl", "the salt", "the napkins", "the tins", "the pans",
     "the glasses", "the tea towels", "the flowers", "the post", "the medicine box", "the coffee pot",
     "the honey", "the flour", "the candles", "the batteries", "the keys", "the newspapers", "the photos",
     "the sewing box", "the pepper", "the cereal", "the rice", "the pasta", "the teapot", "the vase",
     "the cookbook", "the scissors", "the torch", "the plant", "the clock", "the matches", "the oven gloves"]
  PEOPLE:
    ["my daughter", "my son", "my granddaughter", "my grandson", "my neighbour", "the cleaner", "the nurse",
     "my sister", "my husband", "the carer", "Maria", "Peter", "my friend Anne", "the lady from next door",
     "my brother", "my niece", "my nephew", "the doctor", "the postman", "Susan", "Robert", "Helen", "Michael",
     "my cousin", "the boy from upstairs", "my daughter-in-law", "the girl from the church", "Klaus", "Ingrid",
     "my old friend Rose", "the man from the council", "the home help", "my sister-in-law", "our vicar"]
  WHEN:
    ["yesterday", "last night", "this morning", "the other day", "last week", "on sunday", "after lunch",
     "before dinner", "this afternoon", "last weekend", "on tuesday", "after breakfast", "a while ago",
     "on monday", "on wednesday", "on thursday", "on friday", "on saturday", "two days ago", "at christmas",
     "at easter", "last month", "in the summer", "before the holidays", "when it was raining", "this week",
     "the day before yesterday", "a few days ago", "at the weekend", "first thing today"]
  FOODS:
    ["tea", "coffee", "cocoa", "soup", "porridge", "toast", "sandwiches", "pancakes", "an omelette", "stew",
     "rice", "fish", "chicken", "biscuits", "scones", "jam", "marmalade", "cheese", "yoghurt", "muesli",
     "cornflakes", "apples", "bananas", "oranges", "grapes", "plums", "cherries", "carrots", "potatoes", "peas",
     "cabbage", "beetroot", "lentils", "noodles", "dumplings", "sausages", "ham", "eggs", "bacon", "muffins",
     "crumpets", "trifle", "custard", "pudding", "strudel", "gingerbread", "lemonade", "cider", "sherry",
     "goulash", "risotto", "pie", "quiche", "salmon", "mushrooms", "spinach", "cucumber", "honey cake"]
  PLACES:
    ["shops", "market", "doctor", "pharmacy", "post office", "hairdresser", "bakery", "church", "library",
     "butcher", "dentist", "garden centre", "bank", "town hall", "swimming pool", "cinema", "park", "cemetery",
     "hospital", "supermarket", "florist", "community centre", "day centre", "train station", "chemist",
     "optician", "museum", "allotment", "village hall", "choir practice", "bingo", "physiotherapist"]
  ACTIVITY:
    - "came back from the {place}"
    - "went to the {place}"
    - "[made|had|cooked|ate] {food}"
    - "[bought|got|brought home] [some |]{food} [from the {place}|]"
    - "did the [dishes|washing up|laundry|ironing|shopping|crossword|hoovering|dusting]"
    - "[watered|cleaned|trimmed] the [plants|windows|kitchen|hedge|roses|balcony]"
    - "was [tidying up|cooking|baking a cake|cleaning|sorting the cupboards|putting the shopping
       away|knitting|reading|writing letters|watching television|listening to the radio]"
    - "had [visitors|guests|the family round|my tea|a nap|a bath|a phone call]"
    - "[emptied|filled|unpacked] the [dishwasher|shopping bags|boxes|basket]"
    - "[fed|walked] the [cat|dog|birds]"
    - "went [for a walk|to bed early|to the garden|out for lunch]"
  NARRATIVE:
    - "[I think|I'm pretty sure|if I remember right|I believe|as far as I know|] {who}
       [put|left|stuck|tidied|popped] it [away|back|] {loc} when [I|we|she|he] {activity} {when}"
    - "{who} [was here|came round|came over|visited|dropped by] {when} and [she|he] [always|usually|]
       [puts|tidies|keeps] things {loc}"
    - "I [had|used] it {when} when I {activity}[, and then I put it {loc}|]"
    - "[we|I] [always|usually|normally] keep [those|them|that kind of thing|all of those] {loc}[, next to
       {thing}|]"
    - "[last time|the last time] I [saw|had|used] it [it was|I think it was] {loc}"
    - "[after|before] I {activity} I [must have|probably|might have] [put|left] it {loc}"
    - "{who} [said|told me] [she|he] [put|left] it {loc}[ {when}|]"
    - "it [lives|belongs|goes] {loc}[, with {thing}| with the others|]"
    - "I [remember|know] [putting|leaving] it {loc} {when}"
  NARRATIVE_NO_LOC:
    - "I [had|used] it {when} when I {activity}"
    - "{who} [gave|brought|bought] it [for|to] me {when}"
    - "I [always|usually|normally] use it when I {activity}"
    - "I haven't [seen|had|used] it since {when}"
    - "{who} [used|borrowed|washed] it {when}"
  REASONS:
    - "I [want|need|would like] to [make|have] [some|a cup of|a bit of|a little]
       [tea|coffee|cocoa|soup|juice|water|milk|lemonade|porridge]"
    - "I [want|need] it for [the|my] {food}"
    - "I'm [having|making] {food} [later|now|tonight]"
    - "{who} is [coming over|coming round|visiting] [later|this afternoon|tonight|for tea|for dinner|tomorrow]"
    - "I [need|want] it for [my pills|my medicine|the soup|my breakfast|the cake|the garden|my tea|dinner|the
       dog|the grandchildren|my vitamins|the salad|the picnic]"
    - "[mine|the other one] is [dirty|broken|in the dishwasher|chipped|still in the sink|cracked|lost]"
    - "I [want|like] to [use|have] the [nice|good|old|usual|same|favourite] one [today|for once|again|]"
    - "I'm [making|getting] [lunch|dinner|breakfast|a snack|things ready|a pudding] [for {who}|now|]"
    - "[the doctor|the nurse] [said|told me] I [should|must] [drink more water|take my tablets|eat something]"
    - "[we're|I'm] [having|planning] a [little party|picnic|birthday tea|card game] [later|tomorrow|on sunday]"
  OFF_TASK:
    - "[oh|well|you know|] it's [so|really|very|quite|]
       [cold|warm|hot|dark|chilly|sunny|windy|rainy|foggy|grey|humid] [today|in here|outside|this week|again]"
    - "[oh|] my [knees|back|hands|eyes|feet|shoulders|hips|wrists] [are|have been] [bad|aching|sore|playing
       up|stiff] [today|again|this week|lately]"
    - "[did you|have you] [see|seen|hear|heard] the [news|weather forecast|football|quiz show|concert|election
       results] [last night|today|this morning|]"
    - "{who} [phoned|called|rang|wrote] {when}[, she's doing fine|, he's very busy|, they're on holiday|]"
    - "[I must|I need to|I should] [water the plants|call {who}|go to the [shops|doctor|bank|optician]|write to
       {who}|pay the bills|book a taxi] [later|tomorrow|this week|soon]"
    - "[oh|] the [garden|kitchen|window|floor|hallway|bathroom|attic|garage] [needs|could do with] [cleaning|a
       tidy|some work|watering|painting]"
    - "[oh|] I [nearly|almost] forgot[, it's|] {who}'s birthday [next week|on friday|soon|tomorrow]"
    - "[this|that] [reminds me|makes me think] of {who}"
    - "{who} [brought|made|sent] [me|us] {food} {when}"
    - "[I was|we were] at the {place} {when}[, it was [very busy|so crowded|closed|lovely]|]"
    - "[the|my] [cat|dog|budgie|goldfish|tortoise] [is|has been] [sleeping|hiding|miaowing|barking|eating] [all
       day|all morning|a lot|again]"
    - "[my|the] [television|telephone|radio|heating|washing machine|fridge|doorbell] [is|has been]
       [broken|making noises|playing up|very loud] [again|lately|since monday|]"
    - "[we|I] [used to|always] [go|went] to [the seaside|the mountains|the lake|Italy|Spain|Scotland] [every
       summer|for our holidays|when the children were small]"
    - "[my|the] [grandchildren|neighbours|nieces] [are|were] [coming|visiting|staying] [at the weekend|for
       christmas|next month]"
    - "[oh|] [these|those] [tomatoes|roses|apples|strawberries|beans] [are|were] [lovely|growing well|very
       expensive|from the market]"
  ELD_SELF_TALK:
    - "now where did I put it"
    - "let me think"
    - "[hmm|oh|] where [was|is] it [now|again|]"
    - "[oh|hmm|] what was it [called|again|now]"
    - "[now|] let me see"
    - "[hmm|um|] I'm trying to remember"
    - "[oh dear|oh|] my memory"
    - "[wait|hang on|hold on] [a second|a minute|a moment|]"
  ELD_ABANDON:
    - "[can|could] you [get|find|bring] me the"
    - "I [need|want] the"
    - "where's my"
    - "look in the"
    - "I think it's in the"
    - "is it"
  ELD_ABANDON_LINK:
    ["no wait", "actually", "hang on", "sorry", "oh no", "I mean", "no", "wait"]
  ELD_OPEN_OBJECT:
    - ["[can|could|would] you [please|maybe|] [get|bring|fetch|find|grab|pass] me {np}[ please| for me|]",
       "instruct"]
    - ["[get|bring|fetch|find] me {np}[ please| would you| for me|]", "instruct"]
    - ["I'd [like|love] {np}[ please| now|]", "instruct"]
    - ["I [need|want] {np}[ please| now| again|]", "instruct"]
    - ["I'm [looking for|trying to find|after|missing] {np}", "explain"]
    - ["could I [have|get] {np}[ please|]", "instruct"]
    - ["[can|would] you give me {np}[ please|]", "instruct"]
    - ["I need you to [find|get|look for] {np}", "instruct"]
    - ["[do you think you|would you mind if you|] could [get|find] {np} for me", "instruct"]
    - ["[I was wondering|I wonder] if you could [get|find|bring] me {np}", "instruct"]
    - ["[there's|I have] {np} [somewhere|around here|here somewhere] [I need|I want|that I need]", "explain"]
    - ["[help me find|see if you can find] {np}", "instruct"]
  ELD_LOC_SUFFIX:
    - "from {locn}"
    - "{loc}"
    - ", it's {loc}"
    - ", the one {loc}"
    - "out of {locn}"
    - ", {loc}"
    - "[which is|that's|it's] [kept|sitting|] {loc}"
  ELD_LOC_SUFFIX_GUESS:
    - ", I think it's {loc}"
    - ", maybe {loc}"
    - ", it should be {loc}"
    - "from {locn} I think"
    - ", probably {loc}"
    - ", it [could|might] be {loc}"
    - ", [I'd say|I guess] {loc}"
    - ", I [last|] saw it {loc}[ I think|]"
  ELD_OPEN_LOC_ONLY:
    - ["[can|could] you get me something [from|out of] {locn}", "instruct"]
    - ["[could|would] you [look|have a look] {loc} for me", "instruct"]
    - ["there's something {loc} [I need|I want|for me]", "explain"]
    - ["I need something from {locn}", "instruct"]
    - ["[can|could] you open {locn}[ please|]", "instruct"]
    - ["[check|look in] {locn} for me", "instruct"]
    - ["would you get something out of {locn}", "instruct"]
  ELD_OPEN_NEITHER:
    - ["[can|could] you help me find something", "instruct"]
    - ["I need something", "explain"]
    - ["[could|would] you get something for me", "instruct"]
    - ["I'm looking for something", "explain"]
    - ["can you help me[ please| a moment| for a second|]", "instruct"]
    - ["I [lost|can't find] something", "explain"]
    - ["would you help me look for something", "instruct"]
    - ["I want you to get me something", "instruct"]
    - ["[I need|I'd like] [your help|a hand] with something", "explain"]
  ELD_GIVE_OBJECT:
    - "{np}"
    - "{np}"
    - "{np} please"
    - "I want {np}"
    - "it's {np}"
    - "I'd like {np}"
    - "um {np}"
    - "{np}, I need {np}"
    - "just {np}"
    - "oh {np}"
    - "[I'm after|I need] {np}"
    - "[well|] {np} [I think|]"
  ELD_GIVE_ATTR:
    - "{one}"
    - "{one}"
    - "{attr}"
    - "{one} please"
    - "it's {attr}"
    - "the {attr}"
    - "{attr} one"
    - "{one} I think"
    - "[the|that] {attr} one [please|]"
    - "it's the {attr} one"
  ELD_CLARIFY_ATTR:
    - "{one}"
    - "{one}"
    - "{one} I mean"
    - "I mean {one}"
    - "the {attr}"
    - "{one} please"
    - "[oh|and|] it's {one}"
    - "{one}, not [any|just any] one"
    - "[I want|I need|I'd like] {one}"
    - "[the one that's|the one that is|it's the] {attr} [one|]"
    - "[just|only] {one}[ please|]"
  ELD_GIVE_LOC:
    - "{loc}"
    - "{loc}"
    - "it's {loc}"
    - "{locn}"
    - "it's {loc} I think"
    - "should be {loc}"
    - "I put it {loc}"
    - "look {loc}"
    - "{loc} there"
    - "[I keep it|it lives|it's always] {loc}"
  ELD_GIVE_LOC_GUESS:
    - "I think it's {loc}"
    - "maybe {loc}"
    - "probably {loc}"
    - "try {locn}"
    - "{loc} maybe"
    - "I guess {loc}"
    - "it might be {loc}"
    - "[hmm|um|well] [maybe|perhaps] {loc}"
    - "[could be|might be] {loc}[, I'm not sure| I think|]"
  ELD_DONT_KNOW:
    - ["I don't know", ["explain", "reply-w"]]
    - ["I'm not [sure|certain]", ["explain", "reply-w"]]
    - ["I don't remember", ["explain", "reply-w"]]
    - ["[no idea|no clue]", ["explain", "reply-w"]]
    - ["I forgot where I put it", ["explain", "reply-w"]]
    - ["[hmm|oh] I [don't|really don't] know", ["explain", "reply-w"]]
    - ["I [can't|cannot] remember [where|now|]", ["explain", "reply-w"]]
  ELD_DEICTIC_LOC:
    - "over there"
    - "in there"
    - "there"
    - "that one over there"
    - "right there"
    - "[in|up|down] there"
    - "[that|this] one"
  ELD_DEICTIC_OBJ:
    - "that one"
    - "[that|this|the] one [there|here|over there|I'm pointing at|on the left|on the right|at the back|in
       front|in the middle|at the end|at the side|]"
    - "[that|this] [one|] [there|here], [yes|please|]"
    - "[no|] [this|that|the] one [right |]there"
    - "[that|this] [thing|one] [there|here] [please|]"
    - "[give me|I want|I mean] [that|this] one"
  ELD_YES:
    extends: SHORT_YES
    add:
      - "yes that's it"
      - "that's the one"
      - "yes please"
      - "that's it"
      - "yeah that one"
      - "yes yes"
      - "[yes|yeah] [that's|that is] [it|the one|right]"
      - "[lovely|perfect|great] that's it"
  ELD_YES_LOC:
    extends: SHORT_YES
    add:
      - "yes in there"
      - "that's right"
      - "[yes|yeah] [in|that] [there|one]"
  ELD_NO:
    - "no"
    - "nope"
    - "no not that one"
    - "no that's not it"
    - "not that"
    - "no no"
    - "hmm no"
    - "[no|oh no] [not that|that's not] [one|it|the one]"
  ELD_NO_LOC:
    - "no"
    - "no not there"
    - "nope"
    - "not there"
    - "no no"
    - "[no|oh no] not [there|that one]"
  ELD_NOT_THERE:
    - "{loc}, not {wrong}"
    - "it's {loc}, not {wrong}"
    - "I said {loc}, not {wrong}"
    - "not {wrong}, {loc}"
    - "[no|] {loc}[ I said|], not {wrong}"
  ELD_NAMED_DEIXIS:
    - "{one} there"
    - "that one, {one}"
    - "{one}, that one"
    - "[this|that] one, {one}"
    - "{one} [here|there]"
  ELD_CLARIFY_X:
    - "{x}"
    - "{x}"
    - "{x} please"
    - "I [said|meant|wanted] {x}"
    - "[it's|I need|I want] {x}"
    - "[no|] {x}[, that one| I said|]"
    - "[I'm after|I was asking for] {x}"
  ELD_NO_CORRECT:
    - "no, {x}"
    - "no {x}"
    - "no no {x}"
    - "no, I said {x}"
    - "not that one, {x}"
    - "no I mean {x}"
    - "[no|oh no] [sorry|], {x}"
  ELD_THANKS:
    - "thank you"
    - "thanks"
    - "great thank you"
    - "thank you very much"
    - "oh good thanks"
    - "perfect"
    - "thank you dear"
    - "lovely thanks"
    - "[oh|] [lovely|wonderful|brilliant|great] [thanks|thank you|]"
    - "[that's|that is] [lovely|kind|great|perfect][, thank you|, thanks|]"
    - "[thank you|thanks] [so much|a lot|very much], [that's the one|that's it|that's lovely]"
    - "[oh|ah] [finally|there it is|good], [thank you|thanks]"
  ELD_ACK:
    {extends: SHORT_YES}
  ELD_REGUESS:
    - ["{loc}", "explain"]
    - ["{loc} maybe", "explain"]
    - ["maybe {loc}", "explain"]
    - ["maybe it's {loc} then", "explain"]
    - ["try {locn}", "instruct"]
    - ["then it must be {loc}", "explain"]
    - ["oh maybe I put it {loc}", "explain"]
    - ["look {loc}", "instruct"]
    - ["hmm try {locn} then", "instruct"]
    - ["could be {loc}", "explain"]
    - ["then {loc}", "instruct"]
    - ["[have a look|look] {loc} [then|instead|]", "instruct"]
    - ["[oh|hmm|well] [perhaps|maybe] {loc} [then|after all|]", "explain"]
  ELD_TELL_LOC:
    - ["{loc}", "explain"]
    - ["{locn}", "explain"]
    - ["it's {loc}", "explain"]
    - ["oh it's {loc}", "explain"]
    - ["no it's {loc}", "explain"]
    - ["it's not there, it's {loc}", "explain"]
    - ["check {locn}", "instruct"]
    - ["look {loc}", "instruct"]
    - ["[it's|I keep it] {loc} [actually|you know|]", "explain"]
    - ["[try|look in] {locn} [instead|]", "instruct"]
  ELD_GIVE_UP:
    - ["never mind, forget it", "instruct"]
    - ["oh forget it", "instruct"]
    - ["never mind", "instruct"]
    - ["it doesn't matter, leave it", "explain"]
    - ["let's forget it", "instruct"]
    - ["forget about it, it's not important", "explain"]
    - ["[oh|well] [leave it|don't worry]", "instruct"]
  ELD_QUERY_YN:
    - "do you see it?"
    - "did you find it?"
    - "is it there?"
    - "can you see it?"
    - "anything?"
    - "is it in there?"
    - "have you got it?"
    - "[any luck|found it]?"
    - "[can|do] you find it?"
    - "[is it|is there one] [in there|there][ then|]?"
    - "[have you|did you] [found|find] [it|anything] [yet|]?"
  ELD_QUERY_W:
    - "what's in there?"
    - "what do you see?"
    - "what else is there?"
    - "what have you got there?"
    - "what's there?"
    - "what [can|do] you see [in there|]?"
    - "what [else |][have you found|is in there]?"
  ELD_ALIGN:
    - "you see it?"
    - "okay?"
    - "got it?"
    - "you know which one?"
    - "see?"
    - "alright?"
    - "[you see|see] what I mean?"
  ELD_CHECK:
    - "is that {one}?"
    - "that's {np}, right?"
    - "is that {np}?"
    - "that's {one}?"
    - "the {attr}?"
    - "[is that|that's] the {attr} one?"
  ELD_CLARIFY_OTHER:
    - "the other one"
    - "the other one there"
    - "that other one"
    - "the one next to it"
    - "[no|] the other one"
    - "[not that|] the one [beside|behind|next to] it"
  ELD_OPEN_SELF:
    - "it's in here"
    - "here, look"
    - "in here"
    - "it's right here"
    - "look in here"
    - "[look|see] it's here"
  # Open repair initiators ("pardon?"): a query-w for the content again (docs/ANNOTATION.md).
  REPAIR_OPEN:
    - "pardon?"
    - "sorry?"
    - "what?"
    - "sorry, what?"
    - "what did you say?"
    - "say that again?"
    - "sorry, I didn't [catch|hear] that"
    - "come again?"
    - "[sorry|] what was that?"
  HEL_REPAIR_LOC:
    - "sorry, where?"
    - "where did you say?"
    - "where was it?"
    - "sorry, where was that?"
    - "pardon, where?"
    - "where [again|did you say it was]?"
  HEL_REPAIR_OBJ:
    extends: REPAIR_OPEN
    add:
      ["the what?", "which one did you say?", "sorry, the what?", "what was it you wanted?"]
  ELD_REPEAT:
    - "{x}"
    - "{x}"
    - "I said {x}"
    - "{x}, I said"
    - "[oh|] {x}"
  HEL_READY:
    extends: SHORT_YES
    add:
      ["so", "okay so", "right so", "let's see"]
  HEL_ASK_OBJECT:
    - ["what are [you|we] looking for[ then| today|]?", "query-w"]
    - ["what do you need[ then| today|]?", "query-w"]
    - ["what can I [get|find|bring] you?", "query-w"]
    - ["what is it[ you need| you want|]?", "query-w"]
    - ["what would you like[ me to get| me to find|]?", "query-w"]
    - ["what should I [get|find|look for]?", "query-w"]
    - ["what do you want me to [get|find|fetch]?", "query-w"]
    - ["[sure|of course|okay], what is it?", "query-w"]
    - ["[and|so] what [is it|do you need]?", "query-w"]
    - ["what [can I do for you|are you after]?", "query-w"]
  HEL_ASK_ATTR:
    - "which one?"
    - "which colour?"
    - "what colour is it?"
    - "which {type}?"
    - "what colour?"
    - "which one do you want?"
    - "what colour {type}?"
    - "the what?"
    - "[which|what] colour is the {type}?"
    - "there are [a few|several|two|some], which one?"
    - "which {type} [do you mean|do you want]?"
  HEL_ASK_LOC:
    - "where is it?"
    - "where should I look[ then| first|]?"
    - "where do you [keep|usually keep] it?"
    - "and where is that?"
    - "where would it be[ then|]?"
    - "where did you [put|leave] it?"
    - "okay where?"
    - "where can I find it?"
    - "where is the {type}[ then|]?"
    - "and where?"
    - "where do I look?"
    - "[okay|] where [is it|would I find it][ then|]?"
    - "[any idea|do you know] where it [is|could be]?"
  HEL_ASK_LOC_AGAIN:
    - "where else[ then|]?"
    - "where else could it be?"
    - "where else should I look?"
    - "so where is it then?"
    - "where else do you keep it?"
    - "[okay|hmm] where else?"
    - "[any other|another] idea where it [is|could be]?"
    - "where [else |]might it be?"
  HEL_VERIFY_TYPE:
    - ["{np}?", "check"]
    - ["{np}, right?", "check"]
    - ["you want {np}?", "query-yn"]
    - ["so {np}?", "check"]
    - ["did you say {np}?", "query-yn"]
    - ["{np} you said?", "check"]
    - ["you mean {np}?", "check"]
  HEL_VERIFY_LOC:
    - ["[in here|in this one|in there][, you mean|, right| then|]?", "check"]
    - ["this one?", "check"]
    - ["{locn}[, right| you said|]?", "check"]
    - ["is it in [here|this one|there][ then|]?", "query-yn"]
    - ["here?", ["check", "align"]]
    - ["[this|that] {locw}[, right|]?", "check"]
    - ["you mean [here|in here]?", "align"]
    - ["{loc}[ you said| then|]?", "check"]
    - ["[is it|would it be] {loc}[ then|]?", "query-yn"]
    - ["here, right?", "align"]
    - ["this one, you mean?", "align"]
    - ["over here?", ["check", "align"]]
    - ["you mean this {locw}?", "align"]
    - ["[should I look|do I look] [in here|in this one|{loc}]?", "query-yn"]
  HEL_OPEN_TALK:
    - ["[let me|I'll|I will|let's] [look|have a look|check|see][ {loc}| in here| now| for you|]", "explain"]
    - ["[okay|right|alright] [let's see|let me see|let me have a look][ then| here|]", ["explain",
       "acknowledge"]]
    - ["[I'll|let me] [open|try|check] {locn}[ then| first| for you|]", "explain"]
    - ["[let's see|hmm|right] what [do we have|have we got|is] [in here|here]", "explain"]
    - ["okay", "acknowledge"]
    - ["alright", "acknowledge"]
    - ["sure", "acknowledge"]
    - ["[one moment|just a second|hang on][, let me look|, I'm looking|]", "explain"]
    - ["[okay|sure|right] [I'll have a look|I'm looking|let me look]", ["explain", "acknowledge"]]
  # HEL's confirmation of a confusable word after a failed search ({alt}: the value asked about, {heard}: what
  # HEL heard); answered "yes" (reply-y) or "no, the red one" (reply-n), never misheard again.
  HEL_CONFIRM:
    - ["sorry, was it {alt}?", "check"]
    - ["{heard}? or did you say {alt}?", "check"]
    - ["did you say {alt}?", "query-yn"]
    - ["I can't see {heard}, did you say {alt}?", "query-yn"]
    - ["{alt}, did you say?", "check"]
    - ["hang on, {alt}? not {heard}?", "check"]
    - ["[oh|hmm] was that {alt}?", "check"]
  ELD_CONFIRM_YES:
    extends: SHORT_YES
    add:
      - "yes, {x}"
      - "that's right, {x}"
      - "yeah {x}"
      - "yes please"
      - "[yes|right|mhm] {x}"
  ELD_CONFIRM_NO:
    - "no, {x}"
    - "no, I said {x}"
    - "no no, {x}"
    - "[no|] {x}"
  HEL_NOT_HERE:
    - ["[it's|it is] not [here|in here|in this one][, I'm afraid|, sorry|]", "explain"]
    - ["I [don't|can't] see [it|one|any][ in here| here|, sorry|]", "explain"]
    - ["there's no {type} [in here|here|in this one]", "explain"]
    - ["[nothing|there's nothing] [here|in here]", "explain"]
    - ["[hmm|no|oh] [it's not|nothing] in here", "explain"]
    - ["I can't find [it|one|anything like that][ here|]", "explain"]
    - ["no {type} [here|in here|anywhere here]", "explain"]
    - ["it's not {loc}[, sorry|, I'm afraid|]", "explain"]
    - ["no, not here", ["explain", "reply-n"]]
    - ["[there's|I see] [only|just] {thing} [in here|here]", "explain"]
    - ["[no luck|no joy] [here|in here|]", "explain"]
    - ["I [looked|checked] [everywhere|all over|properly] [in here|here], [nothing|it's not here]", "explain"]
  HEL_SHOW_PLAIN:
    - ["[this one|this|this one here|this here|that one]?", ["query-yn", "check"]]
    - ["[is it|is this|would it be] [this one|this|this one here|the one here][ then| maybe|]?", "query-yn"]
    - ["[how about|what about] [this one|this|this one here][ then|]?", "query-yn"]
    - ["you mean [this one|this|this one here|this here|the one I'm holding]?", "check"]
    - ["[this one|this|this here], [right|yes|correct|is it|isn't it]?", "check"]
    - ["[like this|something like this|this kind of thing|one like this]?", "query-yn"]
    - ["[is this|is that] [the one|it|what you want|what you mean|what you're looking for|yours]?", "query-yn"]
    - ["[I found|I've got|here's] [this one|one|something], is [this|that] [it|the one|right]?", "query-yn"]
    - ["[so|and|okay] [this one|this]?", "check"]
    - ["[do you mean|was it] [this one|this]?", "query-yn"]
  HEL_SHOW_NAMED:
    - ["{np}[, right|, yes| then|]?", "check"]
    - ["[is this|is it|would this be] {np}[ then| you mean|]?", "query-yn"]
    - ["[this|that] {type}[, right|]?", "check"]
    - ["is it [this|the] {attr} one[ then|]?", "query-yn"]
    - ["{one}[, you mean|, right|]?", "check"]
    - ["[I've got|here's|I found] {np}, [is that it|is that the one|is that right]?", "query-yn"]
  HEL_TAKEOUT_TALK:
    - ["let's see", "explain"]
    - ["[here's|there's] {a_np}[ here| in here|]", "explain"]
    - ["I've [got|found] {a_np}", "explain"]
    - ["there's one", "explain"]
    - ["okay there", "explain"]
    - ["let me [get|take] it [out|]", "explain"]
    - ["[oh|ah] [I see one|there's something]", "explain"]
  HEL_HANDOVER:
    - ["here you go", ["explain", "acknowledge"]]
    - ["here you are[ then| now|]", "acknowledge"]
    - ["there you [go|are][ then|]", "acknowledge"]
    - ["here it is[ then| now|]", "explain"]
    - ["here", "acknowledge"]
    - ["here's your {type}[ then|]", "explain"]
    - ["[this is|there's] your {type}", "explain"]
    - ["[found it|got it], here you [go|are]", "explain"]
  HEL_PUTBACK:
    - ["[sorry|oh sorry|my mistake|oops]", "acknowledge"]
    - ["oh okay", "acknowledge"]
    - ["I'll put it back[ then|]", "explain"]
    - ["[okay|alright] not this one[ then|]", "acknowledge"]
    - ["alright", "acknowledge"]
    - ["[back it goes|I'll put this away]", "explain"]
  HEL_ACK:
    extends: SHORT_YES
    add:
      - "got it"
      - "okay {np}"
      - "all right"
      - "okay sure"
      - "[okay|right|alright], {np}"
      - "[okay|sure] I'll [look|find it|have a look]"
      - "[right|okay] [I see|understood]"
  HEL_BACKCHANNEL:
    ["mhm", "uh-huh", "yeah", "right", "okay", "oh", "I see", "ah"]
  HEL_OFF_TASK_REPLY:
    - "oh really"
    - "oh dear"
    - "I see"
    - "oh that's nice"
    - "mhm"
    - "yes"
    - "oh no"
    - "right"
    - "[oh|] [is that so|how nice|that's good|that's a shame|how lovely]"
    - "[oh|] [I hope|let's hope] [it gets better|it's fine|so]"
    - "[yes|mm] [indeed|it is|I know]"
  HEL_WELCOME:
    - "you're welcome"
    - "no problem"
    - "sure"
    - "my pleasure"
    - "you're welcome dear"
    - "anytime"
    - "[no problem|not at all|don't mention it][ at all|]"
    - "[glad|happy] to help"
  HEL_YES:
    - "yes"
    - "yeah"
    - "yes I see it"
    - "yep"
    - "got it"
    - "uh-huh"
    - "[yes|yeah] [I've got it|I found it|it's here]"
  HEL_NOT_YET:
    - "not yet"
    - "no"
    - "no not yet"
    - "hmm no"
    - "nope"
    - "not yet, wait"
    - "[no|not] [yet|so far][, still looking|]"
  HEL_DESCRIBE:
    - "there's {a_np}"
    - "I see {a_np}"
    - "there are some things here, {a_np}"
    - "{a_np} and some other things"
    - "just {a_np}"
    - "{a_np} and {thing}"
    - "[I can see|I've got] {a_np}[ here|]"
  HEL_SORRY:
    ["okay, sorry", "alright, sorry about that", "okay", "sorry I couldn't find it", "oh okay"]
  FILLERS:
    ["uh", "um", "well", "hmm", "so", "oh", "er", "you know", "I mean", "like", "let's see"]
  # Adverbs a speaker slips in after a pronoun or copula ("could you just", "it's probably").
  SUBJECT_ADVERBS:
    ["just", "actually", "really", "also", "probably", "definitely", "still", "usually"]
  # Discourse markers a speaker opens turns with (three per speaker and session).
  MARKERS:
    ["okay", "so", "right", "well", "now", "and", "oh", "alright", "ah", "then", "erm", "mm", "yes"]
  # How HEL addresses ELD, and ELD HEL, in one session (drawn per session).
  ELD_NAMES:
    ["Margaret", "Mrs Jones", "Anna", "Mr Brown", "Elsie", "Mrs Weber", "Frank", "Dorothy", "Mr Meyer", "Edith",
     "Hans", "Mrs Clarke", "Ruth", "George", "Mrs Patel", "Walter", "Irene", "Mr Novak", "Agnes", "Mrs Lopez",
     "Harold", "Gisela", "Mr Evans", "Hilda", "Mrs Schmidt", "Arthur", "Betty", "Mr Kowalski", "Greta",
     "Mrs Rossi", "Albert", "Martha", "Mr Dubois", "Vera", "Mrs Hughes", "Ernest"]
  HEL_NAMES:
    ["dear", "love", "Tom", "Sarah", "Lisa", "Jan", "Mark", "Julia", "Ben", "Kate", "Paul", "Eva", "Nina",
     "Max", "Sophie", "David", "Laura", "Chris", "Emma", "Lukas", "Hannah", "Sam", "Mia", "Daniel"]
  # Out-of-inventory descriptors of objects (not annotated: they name no inventory value).
  SIZES:
    ["big", "little", "small", "large", "tall", "old", "new", "nice", "good"]
  # Sub-locations: out-of-inventory words around the location word ("the top drawer").
  SUBLOC_BEFORE:
    ["top", "bottom", "middle", "second", "left", "right", "kitchen", "big", "little", "upper", "lower"]
  SUBLOC_AFTER:
    ["under the sink", "by the window", "next to the fridge", "above the sink", "on the left", "on the right",
     "by the door", "near the cooker", "in the corner"]
  LOC_PREP_CONTAINER:
    ["in", "in", "in", "inside", "at the back of", "at the bottom of", "somewhere in", "in the front of",
     "right in"]
  LOC_PREP_SURFACE:
    ["on", "on", "on", "on top of", "at the back of", "at the end of", "somewhere on", "up on", "right on"]
  LANDMARK_PREP:
    ["next to", "behind", "beside", "in front of", "near", "under", "by"]

lexicons:
  # Safe word-for-word variants (`Talk.finish`); scene words are never varied.
  LEXICON:
    "get": ["fetch", "grab", "bring"]
    "think": ["reckon", "guess", "believe", "suppose"]
    "maybe": ["perhaps", "possibly"]
    "probably": ["most likely", "surely"]
    "need": ["need", "want"]
    "always": ["usually", "normally", "always"]
    "very": ["really", "ever so", "so"]
    "remember": ["recall", "remember"]
    "sure": ["certain", "sure"]
    "help": ["help", "assist"]
  ADVERB_AFTER:
    "you": ["just", "maybe", "please", "perhaps", "quickly", "also", "kindly"]
    "i": {extends: SUBJECT_ADVERBS, add: ["honestly", "only"]}
    "it's": {extends: SUBJECT_ADVERBS, add: ["maybe", "normally", "always"]}
    "it": ["just", "probably", "really", "still", "maybe"]
    "that's": ["just", "actually", "really", "definitely"]
    "there's": ["just", "only", "actually", "also", "probably"]
    "is": ["probably", "maybe", "really", "actually"]
    "was": ["probably", "definitely", "actually", "still"]
    "we": ["just", "usually", "always", "normally"]
  USES:
    "cup": ["tea", "coffee", "china", "plastic"]
    "ball": ["tennis", "rubber", "bouncy", "soft"]
    "bottle": ["water", "juice", "milk", "glass", "plastic"]
    "plate": ["dinner", "side", "cake", "china"]
    "spoon": ["tea", "soup", "dessert", "wooden", "metal"]

# The `ood` style's phrase families: the same acts and slots in wording the `home` style never uses
# (a held-out test of perception, docs/DATA_DICTIONARY.md "Realism report"). `Talk.pick` swaps a
# home bank for its family here when `SynthConfig.style` is `ood`.
ood:
  ELD_OPEN_OBJECT:
    - ["[I'm after|I'm wanting|I'd be glad of] {np}[ if that's alright| if you don't mind|]", "instruct"]
    - ["[would you be so kind as to|might you] [hand|pass|reach] me {np}", "instruct"]
    - ["[be a dear and|do me a favour and] [hand|reach|pass] me {np}", "instruct"]
    - ["[fancy|how about] [finding|digging out|tracking down] {np} for me", "instruct"]
    - ["[where's|where has] {np} [got to|gone|disappeared to]", "explain"]
    - ["[I've mislaid|I've misplaced|I can't lay my hands on] {np}", "explain"]
  ELD_OPEN_LOC_ONLY:
    - ["[pop|nip] over to {locn} [would you|for me|]", "instruct"]
    - ["[there's|I've got] something [tucked away|sitting|hidden] {loc}", "explain"]
    - ["[have a rummage|rummage about|dig around] {loc} [would you|for me|]", "instruct"]
  ELD_OPEN_NEITHER:
    - ["[could I trouble you|might I ask you] for [a hand|something|a favour]", "instruct"]
    - ["[I've mislaid|I'm missing|I've lost track of] [a thing|one of my things|something of mine]", "explain"]
    - ["[you couldn't|you wouldn't mind] [help|helping] me [out|a moment|], could you", "instruct"]
  ELD_GIVE_OBJECT:
    - "[oh|ah] {np} [of course|naturally|]"
    - "{np} [if you'd be so kind|if you can manage it]"
    - "[it's|I'm after] {np} [you see|mind|]"
    - "[that'd be|that would be] {np}"
  ELD_GIVE_LOC:
    - "[you'll find it|it'll be|it ought to be] {loc}"
    - "{loc} [of course|naturally|as always]"
    - "[it sits|it lives|we keep it] {loc} [as a rule|normally|]"
    - "[over|round|up] {loc}"
  ELD_GIVE_LOC_GUESS:
    - "[I'd hazard|my guess would be] {loc}"
    - "[could well be|might just be] {loc}"
    - "[perhaps|possibly] {loc} [if I'm honest|at a guess|]"
    - "[I've a feeling|I fancy] it's {loc}"
  ELD_TELL_LOC:
    - ["[no no|oh no] [you'll find it|it ought to be] {loc}", "explain"]
    - ["[have a go|try your luck] {loc}", "instruct"]
    - ["[it's really|it's actually] kept {loc}", "explain"]
  ELD_REGUESS:
    - ["[well in that case|in which case] [have a go|try] {loc}", "instruct"]
    - ["[it'll have to be|it must surely be] {loc}", "explain"]
    - ["[failing that|otherwise] {loc}", "explain"]
  ELD_THANKS:
    - "[much obliged|ta very much|ta|cheers]"
    - "[you're a star|you're an angel|bless you]"
    - "[marvellous|splendid|smashing] [ta|thanks|]"
  HEL_ASK_OBJECT:
    - ["[right|now then] what [are you after|shall I dig out]?", "query-w"]
    - ["[and|so] what [is it I'm finding|are we hunting for]?", "query-w"]
    - ["what [might you want|would you have me fetch]?", "query-w"]
  HEL_ASK_LOC:
    - "[whereabouts|where abouts] [is it|would it be]?"
    - "where [might|ought] I [try|rummage]?"
    - "where [does it live|is it kept] [usually|as a rule|]?"
    - "[any thoughts on|so] where [to look|it is]?"
  HEL_ASK_ATTR:
    - "[what shade|which colour] [is yours|would that be]?"
    - "[a particular|any particular] {type}?"
    - "[there's more than one|there are a couple], [which|what colour]?"
  HEL_NOT_HERE:
    - ["[no sign of it|not a sign of it|no trace] [in here|here|]", "explain"]
    - ["[it's not turned up|nothing's turning up] [in here|here]", "explain"]
    - ["[I've drawn a blank|no joy at all] [here|in here|]", "explain"]
  HEL_OPEN_TALK:
    - ["[right|okey dokey|righto] [let's have a rummage|I'll dig about]", "explain"]
    - ["[I'll|let me] [root around|rummage] {loc}", "explain"]
    - ["righto", "acknowledge"]
  HEL_SHOW_PLAIN:
    - ["[would that be|might it be] [this chap|this fellow|this here]?", "query-yn"]
    - ["[this chap|this fellow]?", ["query-yn", "check"]]
    - ["[this chap|this fellow] you're after?", "check"]
  HEL_HANDOVER:
    - ["[there we are|there we go|and there it is]", "explain"]
    - ["[all yours|over to you]", "acknowledge"]
    - ["[one {type}|your {type}] [coming up|as requested]", "explain"]
  HEL_VERIFY_LOC:
    - ["[in this chap|in this one here][, do you reckon|]?", "check"]
    - ["{locn}[, do you reckon|]?", "check"]
    - ["[might it be|would it be] {loc}?", "query-yn"]
    - ["[along here|round here]?", ["check", "align"]]
  ELD_QUERY_YN:
    - "[any joy|any sign of it]?"
    - "[has it turned up|is it turning up]?"
    - "[found the thing|got it yet]?"
  NARRATIVE:
    - "[it's been|it has been] {loc} [ever since|since] {who} [sorted|rearranged|reorganised] the
       [kitchen|place] {when}"
    - "[knowing me|knowing {who}] it [ended up|wound up] {loc} [after|when] I {activity}"
  REASONS:
    - "[I'm expecting|we're expecting] {who} [round|over] [later on|this evening|shortly]"
    - "[I've a mind to|I fancy] [have|having|make|making] {food} [in a bit|shortly|later on]"
