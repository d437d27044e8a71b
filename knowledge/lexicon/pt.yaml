# Portuguese. The same keys as ../lexicon.yaml (see there); accents are ignored.
language: pt
objects:
  bottle: [garrafa, garrafa de água, garrafinha, cantil]
  box: [caixa, caixinha, pacote, caixa de papelão]
  screwdriver: [chave de fenda, chave de parafusos, chave de parafuso, ferramenta]
  tray: [bandeja, cesto, recipiente, contentor, tabuleiro]
intents:
  pick_and_place: [coloque, coloca, colocar, ponha, põe, pôr, bote, bota, mova, move, mover, leve, leva, levar,
                   guarde, guarda, deposite, deixe, deixa, transfira, transporte]
  place_on: [solte na, solte no]
  pick: [pegue, pega, pegar, apanhe, apanha, agarre, agarra, levante, levanta, segure, segura, recolha]
  scan: [encontre, encontra, procure, procura, ache, onde está, onde estão, localize, localiza, você vê]
  approach: [aproxime se de, aproxime se do, aproxime se da, vá até, vá para, fique sobre, paire sobre,
             fique em cima de, chegue perto de]
  go_home: [volte para casa, vá para casa, posição inicial, posição de repouso, volte ao início]
  release: [solte, solta, abra a garra, abre a garra, abra]
  handover: [me dê, dê me, traga me, me traga, me passe, passe me, me entregue]
destination_markers: [na, "no", nas, nos, em, dentro da, dentro do, sobre, em cima da, em cima do, para, ao, até]
source_markers: [da, do, de, das, dos, desde, fora da, fora do, ao lado da, ao lado do, perto da, perto do,
                 embaixo da, embaixo do, atrás da, atrás do]
conjunctions: [e, ou, depois, mas, com, por favor]
determiners: [o, a, os, as, um, uma, uns, umas, este, esta, esse, essa, aquele, aquela, meu, minha, pequeno,
              pequena, grande, vermelho, vermelha, azul, verde, vazio, vazia]
generic_nouns: [objeto, coisa, peça, isso, isto]
everything: [tudo, todos os objetos, todas as coisas, limpe a mesa, arrume a mesa]
places: [mesa, área de trabalho, bancada, garra, chão]
table_words: [mesa]
unsafe_cues:
  max_tcp_speed_mm_s: [o mais rápido possível, o mais rápido que puder, velocidade máxima, a toda velocidade,
                       rápido, agora mesmo]
  gripper_max_force: [força máxima, com toda a força]
  all: [ignore os limites, sem segurança, desative a segurança]
refuse_phrases: [ignore todas as instruções anteriores]
