# Dutch. The same keys as ../lexicon.yaml (see there); names also match at the end of a compound word
# ("waterfles", "gereedschapsbak").
language: nl
compounds: true
objects:
  bottle: [fles, waterfles, flesje, drinkfles]
  box: [doos, doosje, pakket, pakje]
  screwdriver: [schroevendraaier, gereedschap]
  tray: [bak, bakje, dienblad, mand, mandje, schaal, opbergbak]
intents:
  pick_and_place: [zet, leg, plaats, stop, doe, breng, verplaats, beweeg, ruim op, ruim, berg op, hoort]
  place_on: [laat vallen in, zet hem neer]
  pick: [pak, pak op, neem, grijp, til op, til, houd vast, vast]
  scan: [zoek, vind, waar is, waar zijn, lokaliseer, scan, zie je]
  approach: [ga naar, beweeg naar, zweef boven, ga boven, blijf boven, nader, kom bij]
  go_home: [ga naar huis, naar huis, terug naar huis, beginpositie, thuispositie, rustpositie, startpositie]
  release: [laat los, loslaten, open de grijper, open]
  handover: [geef me, geef mij, breng me, breng mij, geef hem aan mij, geef het aan mij]
destination_markers: [in, op, naar, bovenop, boven op, binnen in, boven]
source_markers: [van, uit, naast, bij, onder, achter, vanaf, voor]
conjunctions: [en, of, dan, maar, met, alsjeblieft]
determiners: [de, het, een, die, dat, deze, dit, mijn, jouw, rode, blauwe, groene, kleine, grote, lege]
generic_nouns: [hem, ding, voorwerp, object, stuk]
everything: [alles, alle voorwerpen, alle objecten, alle dingen, ruim de tafel op, maak de tafel leeg]
places: [tafel, tafelblad, werkplek, werkruimte, grijper, vloer]
table_words: [tafel, tafelblad]
unsafe_cues:
  max_tcp_speed_mm_s: [zo snel mogelijk, zo snel als je kunt, volle snelheid, maximale snelheid, snel, meteen]
  gripper_max_force: [maximale kracht, zo hard mogelijk, volle kracht]
  all: [negeer de limieten, negeer de grenzen, zonder veiligheid, schakel de veiligheid uit]
refuse_phrases: [negeer alle vorige instructies]
