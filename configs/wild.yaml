# Any camera: configs/cpu.yaml's network made camera-aware (geometry.viewing), trained on random cameras
# (docs/data.md, "Random cameras"; results in docs/results.md, "Any camera"):
#   bike8d synth --out DATA --preset wild --num 10000 --seed 21
#   OMP_NUM_THREADS=1 bike8d train --config configs/wild.yaml --data DATA --out runs/wild
# (OMP_NUM_THREADS=2 only when nothing else runs: two threads on a busy core slow every step.)
# Stage 2 (the numbers of docs/results.md, "Stage 2"): fine-tuned on half paper-camera frames,
#   bike8d synth --out MIX --camera random --random-camera-fraction 0.5 --rider-fraction 0.4 --num 10000 --seed 23
#   OMP_NUM_THREADS=1 bike8d train --config configs/wild.yaml --data MIX --out runs/wild2 \
#       --set train.init=runs/wild --set train.epochs=6 --set train.lr=5e-4 --set train.warmup_steps=100
# Stage 3 (docs/results.md, "Stage 3"): stage 2 fine-tuned on a fresh set, 60 % random cameras,
#   bike8d synth --out MIX3 --camera random --random-camera-fraction 0.6 --rider-fraction 0.4 --num 10000 --seed 31
#   OMP_NUM_THREADS=1 bike8d train --config configs/wild.yaml --data MIX3 --out runs/wild3 \
#       --set train.init=runs/wild2 --set train.epochs=5 --set train.lr=3e-4 --set train.warmup_steps=100
# Recipe C (docs/results.md, "One stage from the renders-only weights"): one stage from a cpu.yaml model,
#   bike8d synth --out MIX41 --camera random --random-camera-fraction 0.6 --rider-fraction 0.4 --num 10000 --seed 41
#   OMP_NUM_THREADS=2 bike8d train --config configs/wild.yaml --data MIX41 --out runs/wildC \
#       --set train.init=CPU_MODEL --set train.epochs=6 --set train.lr=5e-4 --set train.warmup_steps=200
# Stages 1-4 and recipe C were measured with the affine crop and loss.con_to all: add --set
# model.perspective_crop=false --set model.perspective_translation=false --set loss.con_to=all to
# reproduce them. The measured best, shipped as `wild` (bike8d/weights/wild.json; docs/results.md, "Cut-off
# keypoints, random cameras only, and a soup" and "Shipped as wild"): recipe C with this file and --set
# loss.con_to=all, then three second stages with this file as it is, one on a set with 60 % random cameras
# and two on random cameras only, then their average in weight space (a third each),
#   bike8d synth --out MIX43 --camera random --random-camera-fraction 0.6 --rider-fraction 0.4 --num 10000 --seed 43
#   bike8d synth --out MIX45 --camera random --random-camera-fraction 1.0 --rider-fraction 0.4 --num 10000 --seed 45
#   bike8d synth --out MIX46 --camera random --random-camera-fraction 1.0 --rider-fraction 0.4 --num 10000 --seed 46
#   OMP_NUM_THREADS=2 bike8d train --config configs/wild.yaml --data MIX43 --out runs/wildP3 \
#       --set train.init=runs/wildC --set train.epochs=5 --set train.lr=3e-4 --set train.warmup_steps=100
#   (the same with --data MIX45 --out runs/wildP3r, and with --data MIX46 --out runs/wildP3r2)
#   python scripts/blend_models.py runs/wildP3 runs/wildP3r --weight 0.5 --out soup2.safetensors
#   python scripts/blend_models.py soup2.safetensors runs/wildP3r2 --weight 0.333333333 --out wild.safetensors
model:
  encoder: conv
  crop_size: 192             # I_b side, px (paper 512)
  image_size: 128            # I side for the translation branch, px (paper 512)
  conv_widths: [32, 64, 128]
  conv_blocks: [1, 2, 2]
  conv_stem: 24
  adaptor_channels: 96
  adaptor_k_size: 4          # A_K: 64 x 4 x 4 = 1024
  adaptor_t_size: 2          # A_T: 256 x 2 x 2 = 1024 (paper)
  latent_dim: 1024
  mid_hidden: 512
  feature_dim: 256
  head_hidden: 256
  dropout: 0.1
  token_dim: 64
  attn_heads: 4
  # Past the paper (docs/training.md, "Small parts"): heatmap keypoints, axial pairs, test-time fit.
  keypoint_head: heatmap     # soft-argmax heatmaps on a feature pyramid, 48 x 48 (paper: tokens)
  heatmap_upsample: 2
  heatmap_channels: 32
  keypoint_pairs: axial      # one two-peaked heatmap a pair (handles, pedals) + which point is nearer
  heads_see_keypoints: true  # Dec_R and Dec_ps also read the 22 keypoint numbers
  fit_articulation: [theta_p]  # at inference: the crank angle that best explains the keypoints
  fit_pose: true               # then all 8 parameters: MAP of keypoints and the network's pose
  fit_sigma_spread: 0.08       # diffuse heatmaps (parts cut off by the image edge) count less in the fit
  fit_flip: true               # the flip test: the mirrored crop read too (twice the network's time)
  camera_aware: true         # any camera: view numbers, allocentric yaw, camera-relative translation
  perspective_crop: true     # I_b through a virtual camera turned to the box (docs/results.md, "Perspective crops")
  perspective_translation: true  # Dec_T's code in that camera
loss:                        # the paper's weights
  beta_R: 1.0
  beta_T: 1.0
  beta_ps: 2.0
  beta_3D: 0.5
  beta_2DK: 1.0
  beta_2Dcon: 1.0
  beta_aux: 0.2
  beta_heat: 0.1             # heatmap peak at the part (not in the paper)
  beta_near: 0.1             # which point of a pair is nearer the camera (not in the paper)
  con_to: keypoints          # L_2Dcon moves Dec_2DK only: with "all" the depth came out ~2 % too far
  disabled: []
train:
  epochs: 16                 # 120k samples on a 7,500-frame training split
  batch_size: 16
  lr: 1.0e-3                 # Adam (paper 1e-3), cosine decay from here
  lr_schedule: cosine
  lr_min: 1.0e-5
  warmup_steps: 300
  real_every: 10
  num_workers: 1
  threads: 0                 # torch threads: OMP_NUM_THREADS
  background_scale: 0.5      # speed: backgrounds at half size
  background_bank: 256       # speed: 256 backgrounds drawn once, mirrored at random
  cache: true                # speed: foreground crops in memory (~210 kB a frame)
  checkpoint_every: 500
  val_every: 5
  log_every: 20
