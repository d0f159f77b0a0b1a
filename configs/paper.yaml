# The paper's recipe (Corral-Soto et al. 2025): frozen SAM ViT-b encoders, 512 px inputs,
# Adam 1e-3, batch 10, 20 epochs, one real batch every 10 synthetic ones. Needs a GPU and
# SAM's sam_vit_b_01ec64.pth (set model.sam_checkpoint, e.g. --set model.sam_checkpoint=/path/...).
model:
  encoder: sam_vit_b
  sam_checkpoint: checkpoints/sam_vit_b_01ec64.pth
  sam_image_size: 1024       # 512 px inputs resized to SAM's 1024: the 256 x 64 x 64 latent of the paper
  crop_size: 512
  image_size: 512
  adaptor_channels: 256
  adaptor_k_size: 2          # 256 x 2 x 2 = 1024
  adaptor_t_size: 2          # 256 x 2 x 2 = 1024 (paper)
  latent_dim: 1024
  mid_hidden: 512
  feature_dim: 256
  head_hidden: 256
  dropout: 0.1
  token_dim: 64
  attn_heads: 4
loss:
  beta_R: 1.0
  beta_T: 1.0
  beta_ps: 2.0
  beta_3D: 0.5
  beta_2DK: 1.0
  beta_2Dcon: 1.0
  beta_aux: 0.2
  disabled: []             # switch terms off: e.g. [ps] (ablation) or [ps, 3D, 2DK, 2Dcon, aux] (6D)
train:
  epochs: 20
  batch_size: 10
  lr: 1.0e-3
  lr_schedule: constant
  real_every: 10
  augment_p: 0.25
  augment_degrees: 30.0
  flip_p: 0.5
  num_workers: 8
  checkpoint_every: 1000
  channels_last: false
  device: auto
