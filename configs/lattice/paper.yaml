# The paper's lattice scales (HPLFlowNet's scales_filter_map, configs/train_ours.yaml),
# finest first. scale_factor multiplies the input positions (metres) before elevation;
# radii count lattice steps; -1 (or absent) = no correlation at this scale.
scales:
  - {scale_factor: 3.0,    blur_radius: 1}
  - {scale_factor: 2.0,    blur_radius: 1}
  - {scale_factor: 1.0,    blur_radius: 1, corr_displacement_radius: 1, corr_patch_radius: 1}
  - {scale_factor: 0.5,    blur_radius: 1, corr_displacement_radius: 1, corr_patch_radius: 1}
  - {scale_factor: 0.25,   blur_radius: 1, corr_displacement_radius: 1, corr_patch_radius: 1}
  - {scale_factor: 0.125,  blur_radius: 1, corr_displacement_radius: 1, corr_patch_radius: 1}
  - {scale_factor: 0.0625, blur_radius: 1, corr_displacement_radius: 1, corr_patch_radius: 1}
