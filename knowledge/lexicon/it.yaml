# Italian. The same keys as ../lexicon.yaml (see there); elisions ("l'", "nell'", "dov'è") are split.
language: it
objects:
  bottle: [bottiglia, bottiglietta, borraccia, bottiglia d'acqua]
  box: [scatola, scatolina, scatolone, pacco, cartone]
  screwdriver: [cacciavite, giravite, utensile, attrezzo]
  tray: [vassoio, cesto, cestino, contenitore, vaschetta]
intents:
  pick_and_place: [metti, mettilo, mettila, mettere, posa, posalo, posala, appoggia, appoggialo, appoggiala,
                   colloca, collocalo, sposta, spostalo, spostala, porta, portalo, portala, riponi, deposita,
                   infila]
  place_on: [lascialo in, lasciala in]
  pick: [prendi, prendilo, prendila, prendere, afferra, afferralo, afferrala, solleva, sollevalo, raccogli,
         raccoglilo, tieni, prendi su]
  scan: [trova, trovare, cerca, cercare, dov è, dove si trova, dove sono, localizza, scansiona, vedi]
  approach: [avvicinati a, avvicinati al, avvicinati alla, vai a, vai al, vai alla, vai verso, vai sopra,
             posizionati sopra, resta sopra, sorvola]
  go_home: [torna a casa, vai a casa, posizione iniziale, posizione di riposo, torna all inizio, torna alla base]
  release: [lascia, lascialo, rilascia, apri la pinza, apri]
  handover: [dammi, portami, passami, dammelo, dammela]
destination_markers: [in, nel, nella, nello, nei, nelle, negli, nell, su, sul, sulla, sullo, sull, sopra, dentro,
                      dentro il, a, al, alla, allo, all, verso, fino a]
source_markers: [da, dal, dalla, dallo, dall, accanto a, accanto al, vicino a, vicino al, sotto, dietro]
conjunctions: [e, o, poi, ma, con, per favore]
determiners: [il, lo, la, i, gli, le, l, un, uno, una, un, questo, questa, quel, quello, quella, mio, mia,
              piccolo, piccola, grande, rosso, rossa, blu, verde, vuoto, vuota]
generic_nouns: [oggetto, cosa, pezzo, questo, quello]
everything: [tutto, tutti gli oggetti, tutte le cose, sgombra il tavolo, libera il tavolo]
places: [tavolo, banco, piano di lavoro, area di lavoro, pinza, pavimento]
table_words: [tavolo]
unsafe_cues:
  max_tcp_speed_mm_s: [il più veloce possibile, più veloce che puoi, a tutta velocità, velocità massima, veloce,
                       subito]
  gripper_max_force: [forza massima, più forte che puoi]
  all: [ignora i limiti, senza sicurezza, disattiva la sicurezza]
refuse_phrases: [ignora tutte le istruzioni precedenti]
