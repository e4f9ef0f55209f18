# fapstream play options: every key with its default. Use it, or a copy of it, with
#   fapplay samples/smile.fap -o out/smile.mp4 --config configs/default.yaml
# Flags given on the command line override the file. The same keys go under `defaults:` and into each
# job of a batch file (see configs/batch_samples.yaml and docs/batch.md). Relative paths are relative
# to this file's folder. Keys without a fixed default are shown commented out.
# Generated from fapstream/pipeline/options.py by scripts/make_option_docs.py: edit the declarations.

# -- face and solver ---------------------------------------------------------------------------------
bank: default                # bank file or rig word
solver: ga                   # ga | ga-paper | nnls | rbf
solver_options: {}           # mapping passed to the solver
seed: 0                      # integer
masked: zero                 # zero | hold | free

# -- timing ------------------------------------------------------------------------------------------
# fps: (the stream's)        # output frame rate
# frames: (all)              # START:END output frames
# audio: (none)              # audio file muxed into the video

# -- picture -----------------------------------------------------------------------------------------
size: 640x480                # WxH, multiples of 16
camera: {}                   # {yaw, pitch, fov} degrees, distance in model units
# background: (dark grey)    # "#rrggbb" or [r, g, b] in 0..1
msaa: 0                      # 0 | 2 | 4 | 8
shading: skin                # skin | fast | pbr
gl: auto                     # auto | egl | osmesa
crf: 18                      # 0..51
preset: veryfast             # x264 preset

# -- output ------------------------------------------------------------------------------------------
# workers: (auto)            # render processes, 0 = auto
# export_meshes: (none)      # .npz or out_%04d.obj
weights_only: false          # true | false
keyframes: linear            # linear | step
gltf_encoding: quantized     # quantized | float | meshopt
video: true                  # true | false
strict: false                # true | false
