# Per-job overrides: size, camera, solver, seed, frame ranges, GIF / PNG / PNG-sequence outputs,
# lossless video, mesh export. The output format follows the output's extension.
#   fapplay batch configs/batch_styles.yaml
# Paths are relative to this file's folder (configs/); everything is written under out/styles/.

defaults:
  size: 320x240
  frames: 0:50            # output frames START:END (END exclusive): keeps the examples quick

jobs:
  - name: smile_front                 # name: shown in the summary (default: the output's file name)
    input: ../samples/smile.fap
    output: ../out/styles/smile_front.mp4

  - name: smile_three_quarter         # a 3/4 view at a bigger size
    input: ../samples/smile.fap
    output: ../out/styles/smile_3q.mp4
    size: 640x480
    camera: {yaw: 35, pitch: 5}

  - name: surprise_nnls               # another solver and seed
    input: ../samples/surprise.fap
    output: ../out/styles/surprise_nnls.mp4
    solver: nnls
    seed: 7

  - name: blink_turn_gif              # an animated GIF at half the frame rate
    input: ../samples/blink_turn.fap
    output: ../out/styles/blink_turn.gif
    size: 160x128
    fps: 12.5
    frames: 0:25

  - name: surprise_still              # one frame as a PNG, from the side, on a light background
    input: ../samples/surprise.fap
    output: ../out/styles/surprise_still.png
    frames: 30:31            # one frame
    camera: {yaw: 60}
    background: "#e8e8ec"
    msaa: 4

  - name: visemes_frames              # a numbered PNG sequence
    input: ../samples/visemes.fap
    output: ../out/styles/visemes/v_%04d.png
    frames: 0:10

  - name: speech_lossless             # lossless H.264 (decodes to the same frames everywhere)
    input: ../samples/speech.fap
    output: ../out/styles/speech_lossless.mp4
    crf: 0
    preset: ultrafast

  - name: expressions_meshes          # meshes only, no video: one .npz with every frame's vertices
    input: ../samples/expressions.fap
    video: false
    export_meshes: ../out/styles/expressions_meshes.npz
    frames: 0:20
