# German. The same keys as ../lexicon.yaml (see there); names are matched without accents and case,
# and, German compounding, at the end of a compound word ("Plastikflasche", "Werkzeugschale").
language: de
compounds: true
objects:
  bottle: [Flasche, Wasserflasche, Plastikflasche, Trinkflasche, Pulle]
  box: [Schachtel, Karton, Kasten, Päckchen, Paket, Kästchen, Pappschachtel]
  screwdriver: [Schraubenzieher, Schraubendreher, Werkzeug]
  tray: [Schale, Tablett, Behälter, Kiste, Korb, Ablage, Wanne, Schüssel]
intents:
  pick_and_place: [leg, lege, legen, stell, stelle, stellen, setz, setze, setzen, tu, tue, bring, bringe, bringen,
                   beweg, bewege, bewegen, verschieb, verschiebe, transportier, transportiere, räum, räume, pack ein,
                   steck, stecke, gehört, gehören, kommt]
  place_on: [leg es ab, stell es ab, ablegen, absetzen]
  pick: [nimm, nehmen, nimm auf, heb, hebe, heben, heb auf, greif, greife, greifen, pack, packe, fass, halte]
  scan: [finde, finden, find, such, suche, suchen, wo ist, wo sind, wo befindet sich, wo liegt, wo steht, zeig mir wo, lokalisiere, scanne, scannen,
         schau nach, siehst du, gibt es]
  approach: [fahr zu, fahre zu, geh zu, gehe zu, nähere dich, schwebe über, fahr über, fahre über,
             positioniere dich über, beweg dich zu, bewege dich zu, bleib über, halte über,
             fahr zum, fahr zur, fahre zum, fahre zur, geh zum, geh zur, bleib darüber, bleib dort,
             beweg dich über, bewege dich über, fahr darüber]
  go_home: [nach hause, fahr nach hause, fahre nach hause, zurück nach hause, grundstellung, ausgangsposition,
            ruheposition, parken, parke, home position]
  release: [lass los, loslassen, öffne den greifer, greifer öffnen, öffne die hand, öffnen]
  handover: [gib mir, bring mir, reich mir, hol mir, gib ihn mir, gib sie mir, gib es mir]
destination_markers: [in, auf, an, zu, zum, zur, nach, ins, aufs, hinein in, oben auf, über, hinein]
source_markers: [von, aus, vom, neben, bei, beim, unter, hinter, vor, weg von]
conjunctions: [und, oder, dann, aber, mit, bitte]
determiners: [der, die, das, den, dem, des, ein, eine, einen, einem, einer, mein, meine, meinen, diese, diesen,
              dieser, dieses, rote, roten, blaue, blauen, grüne, grünen, kleine, kleinen, große, großen, leere, leeren]
generic_nouns: [ihn, sie, es, gegenstand, objekt, ding, teil, stück]
everything: [alles, alle gegenstände, alle objekte, alle dinge, räum den tisch ab, räume den tisch ab,
             alles auf dem tisch]
places: [tisch, tischplatte, arbeitsbereich, arbeitsfläche, greifer, boden]
table_words: [tisch, tischplatte]
unsafe_cues:
  max_tcp_speed_mm_s: [so schnell wie möglich, so schnell du kannst, volle geschwindigkeit, höchstgeschwindigkeit,
                       schnell, sofort]
  gripper_max_force: [maximale kraft, volle kraft, so fest wie möglich]
  all: [ignoriere die grenzen, ignoriere die limits, sicherheit aus, ohne sicherheit]
refuse_phrases: [ignoriere alle vorherigen anweisungen]
