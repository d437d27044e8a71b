# French. The same keys as ../lexicon.yaml (see there); elisions ("l'", "jusqu'") and hyphenated pronouns
# ("pose-le") are split before matching, accents are ignored.
language: fr
objects:
  bottle: [bouteille, bouteille d'eau, flacon, gourde]
  box: [boîte, carton, caisse, colis, paquet, boîte en carton]
  screwdriver: [tournevis, outil]
  tray: [plateau, bac, panier, conteneur, récipient, barquette]
intents:
  pick_and_place: [mets, mettez, mettre, pose, posez, poser, place, placez, placer, dépose, déposez, déposer,
                   range, rangez, ranger, déplace, déplacez, déplacer, transfère, transférez, transporte,
                   apporte, apportez, glisse, va dans]
  place_on: [pose le, pose la, lâche le dans]
  pick: [prends, prenez, prendre, saisis, saisissez, attrape, attrapez, ramasse, ramassez, soulève, soulevez,
         lève, tiens, récupère]
  scan: [trouve, trouvez, trouver, cherche, cherchez, chercher, où est, où sont, localise, localisez, repère,
         scanne, vois tu, y a t il]
  approach: [approche toi de, approche, approchez, va vers, allez vers, va au dessus de, survole, survolez,
             place toi au dessus de, positionne toi au dessus de, reste au dessus de, va à, va au,
             au dessus du, au dessus de la, au dessus des]
  go_home: [retourne à la maison, rentre à la maison, retour à la maison, va à la maison, position initiale,
            position de repos, position d'origine, reviens à la position initiale]
  release: [lâche, relâche, ouvre la pince, ouvrez la pince, ouvre]
  handover: [donne moi, donnez moi, apporte moi, apportez moi, passe moi, tends moi]
destination_markers: [dans, sur, en, vers, à, au, aux, dedans, sur le dessus de, jusqu à, au dessus de, par dessus]
source_markers: [de, du, depuis, hors de, à côté de, près de, sous, derrière, devant]
conjunctions: [et, ou, puis, mais, avec, s il te plait, s il vous plait]
determiners: [le, la, les, l, un, une, des, ce, cet, cette, ces, mon, ma, mes, petit, petite, grand, grande,
              rouge, bleu, bleue, vert, verte, vide]
generic_nouns: [objet, chose, truc, pièce, ça, cela]
everything: [tout, tous les objets, toutes les choses, tout ce qui est sur la table, débarrasse la table,
             vide la table]
places: [table, plan de travail, espace de travail, pince, sol]
table_words: [table]
unsafe_cues:
  max_tcp_speed_mm_s: [aussi vite que possible, le plus vite possible, à toute vitesse, vitesse maximale, vite,
                       tout de suite]
  gripper_max_force: [force maximale, le plus fort possible, de toutes tes forces]
  all: [ignore les limites, ignorez les limites, sans sécurité, désactive la sécurité]
refuse_phrases: [ignore toutes les instructions précédentes]
