# Photographs (issue "From renders to real photos", docs/training.md "Photos", results in docs/results.md):
# configs/cpu.yaml's network, fine-tuned from a cpu.yaml run with the sim-to-real levers on (the shipped
# model is this recipe started from the 8-epoch cpu.yaml run; `init: default` continues the shipped one):
# detector-like boxes of either kind, real background photos, colours and a camera's look, clutter,
# segmenter-like greyed backgrounds, and real keypoints from the dev set's training part.
#   bike8d synth --out DATA --num 10000 --seed 11 --rider-fraction 0.3
#   python scripts/backgrounds.py --out BACKGROUNDS      # street photos without bicycles (a cache)
#   python scripts/real_dev.py --out DEV                  # the real dev set (its "train" part is used)
#   OMP_NUM_THREADS=1 bike8d train --config configs/photo.yaml --data DATA --real DEV --out runs/photo \
#       --set train.init=runs/default --set train.backgrounds=BACKGROUNDS --set train.epochs=2
# (without train.backgrounds the built-in procedural scenes are used; without --real, renders only)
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
  # ... each keypoint trusted as far as its heatmap is sure: on photos the handle and pedal keypoints
  # are poor and their heatmaps wide (docs/results.md, "The test-time fit on photos"; cpu.yaml: off)
  fit_sigma_spread: 0.08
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
  beta_reproj: 0.0           # real batches: the pose's projection at the labels (docs/results.md, off)
  reproj_align: false        # ... after its best 2D shift and scale (1.0 + true: heading better, renders' yaw worse)
  beta_heading: 0.0          # real batches: theta_y against the labelled heading (docs/results.md, off: 1.0 best
                             # on renders, behind on small cyclists in photos)
  disabled: []
train:
  epochs: 4                  # fine-tuning passes over the 7,500-frame training split (shipped: 2)
  batch_size: 16
  init: default              # start from the shipped model (the same network; or a checkpoint path)
  lr: 3.0e-4
  lr_schedule: cosine
  lr_min: 1.0e-5
  warmup_steps: 50
  real_every: 5              # one real batch after every 5 synthetic ones (with --real)
  real_batch_size: 8
  num_workers: 1
  threads: 0                 # torch threads: OMP_NUM_THREADS
  background_scale: 0.5      # speed: backgrounds at half size
  background_bank: 256       # speed: 256 backgrounds drawn once, mirrored at random
  cache: true                # speed: foreground crops in memory
  background_photos: 0.5     # with train.backgrounds: half its street photos, half the procedural scenes
  box_kind: either           # the cyclist box or the bicycle's own (a COCO detector's), half and half
  box_noise: 1.0             # detector-like jitter: scale +-15 %, shift +-10 %, aspect, clipping
  augment_p: 0.5             # the paper's foreground UV rotation, more often and ...
  augment_degrees: 180.0     # ... to any hue
  colour: 0.5                # foreground brightness / contrast / saturation
  photo: 0.7                 # a camera's look: exposure, white balance, blur, noise, JPEG, vignetting
  clutter: 0.3               # a bicycle behind, poles / boxes / people-like blobs in front
  mask_grey: 0.3             # the background greyed by a spoiled mask, as `--segmenter` does
  checkpoint_every: 200
  val_every: 1
  log_every: 20
