//! The variant's paths as before the split: the problem transforms (below the
//! solver) are in [`super::transform`], the analyses per pixel that call the solver
//! (λ*, the contraction verdict) in [`super::analysis`]; both are re-exported here.

pub use super::analysis::{
    contraction_grid, is_contraction, lambda_star_grid, visible_symmetric_max, VISIBLE_RANK_TOL,
};
pub use super::transform::{
    bias_columns, joint_std_scaled, joint_variance, layer_norm_in_place, layer_normalized,
    layer_normalized_mdp, with_l2, FeatureNorm, Scale, Variant, VariantError, DEFAULT_EPS,
};
