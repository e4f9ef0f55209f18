# Golden-frame regression checks in a batch: each job with `golden:` renders its output, then renders
# the chosen frames again and compares them with the PNGs in that folder; a mismatch fails the job
# (difference images go to GOLDEN/_failures/). Make the goldens once, look at them, then check:
#   fapplay batch configs/batch_golden.yaml --update-goldens
#   fapplay batch configs/batch_golden.yaml
# Real goldens belong in your repository (here they go under the git-ignored out/ for the example).

defaults:
  size: 320x240
  frames: 0:40

jobs:
  - name: smile
    input: ../samples/smile.fap
    output: ../out/golden_demo/smile.mp4
    golden: ../out/golden_demo/goldens/smile     # a folder: frame_NNNN.png + golden.json
    golden_frames: [0, 20, 39]                   # output frame numbers [default: 3 spread over the range]

  - name: surprise_side
    input: ../samples/surprise.fap
    output: ../out/golden_demo/surprise_side.mp4
    camera: {yaw: 30}
    golden: ../out/golden_demo/goldens/surprise_side
    tolerance: {pixel: 8, fraction: 0.002, mean: 1.0}   # the defaults; loosen for other GL drivers
