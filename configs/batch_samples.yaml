# Render every sample in samples/ to out/samples/NAME.mp4 (320x240, the built-in head).
#   fapplay batch configs/batch_samples.yaml               # from the repo root
#   fapplay batch configs/batch_samples.yaml --resume      # again: skips what is already current
# Paths are relative to this file's folder (configs/), so ../out is the repo's out/ (git-ignored).
# The summary goes to out/samples/batch_samples.summary.json (the outputs' common folder).

defaults:                 # any play option (see configs/default.yaml); each job may override it
  size: 320x240
  bank: default

jobs:
  - input: ../samples/smile.fap
    output: ../out/samples/smile.mp4
  - input: ../samples/surprise.fap
    output: ../out/samples/surprise.mp4
  - input: ../samples/speech.fap
    output: ../out/samples/speech.mp4
  - input: ../samples/blink_turn.fap
    output: ../out/samples/blink_turn.mp4
  - input: ../samples/expressions.fap
    output: ../out/samples/expressions.mp4
  - input: ../samples/visemes.fap
    output: ../out/samples/visemes.mp4
