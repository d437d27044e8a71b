# Rows of the README's measured table that no speed bench measures (bench/report.py appends them after its
# own). Edit the figure when you re-measure it.
- what: pick-and-place in `cluttered`, seeds 0–9 × screwdriver/bottle/box
  figure: 30 of 30 succeed by ground truth, 0 safety violations (seed 9's screwdriver, stopped last time by a finger brushing a neighbour, now descends at a yaw that clears it)
  reproduce: '`.venv/bin/python bench/bench_families.py --families cluttered --seeds 0-9`'
- what: '"put the screwdriver on top of the box" (default scene)'
  figure: 'resting on the box: centre of mass 24.9 mm inside its top face, 0.0 mm above it, touching, not held'
  reproduce: '`arrc run "put the screwdriver on top of the box"`'
- what: pick-and-place through the real xArm, Dynamixel and RealSense SDKs on emulators of the twin
  figure: 'the default scene succeeds by ground truth; SDK round trip p50 0.34 ms (get_servo_angle), 0.67 ms (set_servo_angle_j) at load 12'
  reproduce: '`.venv/bin/python bench/bench_hardware.py`'
- what: the station, instruction → plan and tree drawn in Chromium (warm)
  figure: 'p50 0.94 s, p95 1.53 s at load 12'
  reproduce: '`.venv/bin/python bench/bench_serve.py --repeats 10`'
- what: files a new action touches
  figure: '2: its module and one `plan_bounds` line in `config/robot.yaml` (1 when it reuses existing bounds)'
  reproduce: '`examples/03_add_an_action.py`'
- what: what bounds indexing against its anchor (issue 15's 3×)
  figure: 'the model at 86 % of one matrix product''s rate on a thread (77 of 89 GFLOP/s); at 100 % with both cores busy throughout the index would give 2.77× its anchor; the indexer of e6d974a runs at the anchor''s rate (25.6 / 25.8 entries/s); int8 per channel is 1.55× per CPU-s but 0.9866 cosine to sentence-transformers (recall@5 unchanged, 0.983)'
  reproduce: '`.venv/bin/python bench/bench_index_limits.py`'
- what: the test suite
  figure: '1,138 tests: 1,126 on both cores in 3 min 41 s, then the 12 of the real-time emulated cell alone in 2 min 49 s (fresh clone, 8 min 57 s with the install)'
  reproduce: '`make test`'
