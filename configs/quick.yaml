# A few minutes on a few hundred frames (CI, smoke runs): small inputs, small encoder.
model:
  encoder: conv
  crop_size: 96
  image_size: 64
  conv_widths: [24, 48, 96]
  conv_blocks: [1, 1, 1]
  conv_stem: 16
  adaptor_channels: 64
  adaptor_k_size: 4          # 32 x 4 x 4: keeps the crop's layout
  adaptor_t_size: 2
  latent_dim: 512
  mid_hidden: 256
  feature_dim: 128
  head_hidden: 128
  token_dim: 32
  attn_heads: 2
train:
  epochs: 60
  batch_size: 8
  lr: 1.0e-3
  val_every: 10
  lr_schedule: cosine
  lr_min: 1.0e-5
  warmup_steps: 20
  checkpoint_every: 100
  num_workers: 1
  background_scale: 0.5
  background_bank: 64
  cache: true
