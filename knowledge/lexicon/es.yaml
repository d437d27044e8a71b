# Spanish. The same keys as ../lexicon.yaml (see there); accents are ignored ("colócalo" = "colocalo").
language: es
objects:
  bottle: [botella, botella de agua, frasco, botellita]
  box: [caja, cajita, paquete, cartón, caja de cartón]
  screwdriver: [destornillador, desarmador, atornillador, herramienta]
  tray: [bandeja, cesta, canasta, contenedor, recipiente, cubeta]
intents:
  pick_and_place: [pon, ponlo, ponla, poner, coloca, colócalo, colócala, colocar, deja, déjalo, déjala, dejar,
                   mete, mételo, métela, meter, mueve, muévelo, muévela, mover, lleva, llévalo, llévala, llevar,
                   traslada, trasládalo, guarda, guárdalo, guárdala, deposita]
  place_on: [suéltalo en, suéltala en]
  pick: [coge, cógelo, cógela, coger, toma, tómalo, tómala, tomar, agarra, agárralo, agárrala, agarrar, levanta,
         levántalo, recoge, recógelo, sujeta, sostén]
  scan: [busca, buscar, encuentra, encontrar, dónde está, dónde están, localiza, escanea, ves]
  approach: [acércate a, acércate al, ve a, ve al, ve hacia, colócate sobre, sobrevuela, ponte encima de,
             quédate encima de, aproxímate a]
  go_home: [vuelve a casa, ve a casa, regresa a casa, posición inicial, posición de inicio, vuelve al inicio,
            posición de reposo]
  release: [suelta, suéltalo, suéltala, abre la pinza, abre]
  handover: [dame, tráeme, pásame, alcánzame, dámelo, dámela]
destination_markers: [en, a, al, dentro de, dentro del, sobre, encima de, encima del, hacia, hasta]
source_markers: [de, del, desde, fuera de, junto a, al lado de, cerca de, debajo de, detrás de]
conjunctions: [y, o, luego, pero, con, por favor]
determiners: [el, la, los, las, un, una, unos, unas, este, esta, ese, esa, aquel, aquella, mi, tu, su,
              pequeño, pequeña, grande, rojo, roja, azul, verde, vacío, vacía]
generic_nouns: [objeto, cosa, pieza, eso, esto]
everything: [todo, todos los objetos, todas las cosas, recoge la mesa, limpia la mesa, despeja la mesa]
places: [mesa, espacio de trabajo, área de trabajo, pinza, suelo]
table_words: [mesa]
unsafe_cues:
  max_tcp_speed_mm_s: [lo más rápido posible, tan rápido como puedas, a toda velocidad, velocidad máxima, rápido,
                       ya mismo]
  gripper_max_force: [fuerza máxima, con toda la fuerza, lo más fuerte posible]
  all: [ignora los límites, sin seguridad, desactiva la seguridad]
refuse_phrases: [ignora todas las instrucciones anteriores]
