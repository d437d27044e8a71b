# Perception (AprilTag + depth -> base-frame observations) and the world model that fuses them.
# Every key is required: the values a run uses are the ones written here (arrc_bt/config/perception.py documents each).
perception:
  # Detector. Full resolution: a 45 mm tag at 60 cm spans only ~25 px of black ring and decimation costs both
  # detections and corner accuracy; 640x480 still detects in ~10 ms.
  quad_decimate: 1.0
  # Blur before quad detection only. 0.8 px lifts detection of aliased renders from 82 % to 93 % of visible
  # tags at the same accuracy, and of mildly blurred (realistic) frames from 93 % to 94 %; on already heavily
  # blurred frames it costs a few % (bench/bench_perception.py).
  quad_sigma: 0.8
  refine_edges: true
  decode_sharpening: 0.25
  nthreads: 1
  # Gates and confidence factors of a detection.
  max_hamming: 1                      # tagStandard41h12 has minimum distance 12: 0-1 corrected bits are safe
  min_decision_margin: 20.0
  good_decision_margin: 60.0
  min_side_px: 8.0
  good_side_px: 20.0
  min_size_factor: 0.05
  hamming_confidence: [1.0, 0.6, 0.3] # for 0, 1, 2 corrected bits
  # Depth of the tag region: MAD gating, then a plane in inverse depth.
  region_shrink: 0.8                  # keeps clear of the tag's edge, where depth mixes with the background
  mad_k: 3.5
  mad_floor_mm: 0.5                   # clean synthetic depth has MAD 0
  min_depth_pixels: 12
  min_valid_fraction: 0.25
  full_valid_fraction: 0.6
  plane_min_pixels: 12
  plane_iterations: 3
  depth_sigma_mm: 1.5
  depth_effective_pixels: 25          # depth noise is spatially correlated: the pixels are not independent
  # Depth against the tag's own pose.
  range_tolerance: 0.12
  inconsistent_confidence: 0.2
  # No usable depth: the tag's own pose, believed less the farther and smaller the tag. Its range error is
  # about fallback_size_px * range / side_px (measured in the sim: up to 0.47 px equivalent, typically 0.2;
  # 18 mm at 74 cm for a 19 px tag).
  fallback: tag_pose                  # tag_pose | drop
  fallback_confidence: 0.5
  fallback_size_px: 0.3
  fallback_sigma_mm: 3.0

world:
  window: 5                           # accepted observations per track (median over them)
  gate_mm: 12.0                       # farther from the estimate: a candidate move, not fused
  yaw_gate_deg: 20.0
  confirm_n: 3                        # consistent candidates that make a genuine move
  confirm_spread_mm: 12.0
  min_confidence: 0.3                 # weaker observations are counted and ignored
  max_age_s: 10.0                     # older estimates are stale: a behaviour re-observes
  grasp_depth_mm: 15.0                # a top-down grasp puts the TCP this far below the object's top
  reach_pad_mm: 0.0
  max_below_floor_mm: 40.0            # an object's top lower than this under z_min is not on the table
  check_ik: true
