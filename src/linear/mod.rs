//! The linear half: expected TD(0) semi-gradient dynamic programming with
//! mean-recentered linear features (see [`solve`] for the math).
//!
//! Every source (Baird, random-feature Baird, an MDP file, a critic's features)
//! only builds a [`Problem`]; [`solve`] and [`grid`] never know where it came from.

pub mod analysis;
pub mod baird;
pub mod grid;
pub mod load;
pub mod mdp;
pub mod points;
pub mod problem;
pub mod random;
pub mod sampled;
pub mod solve;
pub mod transform;
pub mod variant;

pub use grid::{parse_range, Axis, Grid, GridResult, ParamAxes};
pub use problem::{Moments, MomentsAccumulator, Problem, ProblemError, Rows};
pub use solve::algorithm::{Algorithm, AlgorithmProblem, AlgorithmSettings, Param, PixelParams};
pub use solve::ParamGrid;
pub use solve::{
    growth_rate, lambda_star, solve_pixel, Method, PixelResult, Prepared, RatePath, SolveSettings,
    Verdict, LOWRANK_MIN_K,
};
pub use transform::{FeatureNorm, Scale, Variant};
