# fapstream play options: every key with its default. Use it, or a copy of it, with
#   fapplay samples/smile.fap -o out/smile.mp4 --config configs/default.yaml
# Flags given on the command line override the file. The same keys go under `defaults:` and into each
# job of a batch file (see configs/batch_samples.yaml and docs/batch.md). Relative paths are relative
# to this file's folder. Keys whose default is "not set" are shown commented out.

# -- face and solver ---------------------------------------------------------------------------------
bank: default            # a bank file (.npz) or a rig word: default, default@rig, ict:PATH[@rig], dir:PATH[@RECIPES.yaml]
solver: ga               # ga (recommended GA), ga-paper (the paper's GA exactly), nnls, rbf (bank-free baseline)
solver_options: {}       # passed to the solver, e.g. {generations: 150, regions: on}
seed: 0                  # random seed; fixes every random choice, so a render is reproducible
masked: zero             # a FAP masked off in a frame is: zero (neutral, as Xface), hold (last value), free

# -- timing --------------------------------------------------------------------------------------------
# fps: 25                # output frame rate; the stream is resampled [default: the stream's own]
# frames: 10:50         # render only output frames START:END, END exclusive [default: all]
# audio: speech.wav      # audio muxed into the video, padded or trimmed to its length [default: none]

# -- picture -------------------------------------------------------------------------------------------
size: 640x480            # WxH, multiples of 16
camera:                  # degrees; yaw > 0 shows the face's left side
  yaw: 0
  pitch: 0
  fov: 25                # vertical field of view
  # distance: 60         # model units from the face [default: frame the face automatically]
background: [0.16, 0.17, 0.19]   # RGB in 0..1, or "#rrggbb"
msaa: 0                  # antialiasing samples 0, 2, 4, 8 (keep 0 for golden frames)
gl: auto                 # OpenGL platform: auto (EGL, else OSMesa), egl, osmesa

# -- output --------------------------------------------------------------------------------------------
crf: 18                  # x264 quality, 0 (lossless) .. 51; 18 is visually lossless
preset: veryfast         # x264 preset, ultrafast .. veryslow
workers: auto            # render processes; auto = what is fastest here (1 for clips under ~800 frames on 2 cores)
video: true              # false writes no video (then set export_meshes)
# export_meshes: meshes.npz   # also write every frame's mesh: .npz, or an OBJ pattern like mesh_%04d.obj
strict: false            # reject non-standard .fap syntax instead of warning
