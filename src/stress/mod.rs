//! Random-MDP stress sweeps: how often does each recentering point (α, β)
//! diverge on seeded families of random off-policy evaluation problems, and which MDPs
//! make a normalized point diverge?
//!
//! * [`families`] — the seeded generators (dense, sparse, star, near-on-policy);
//! * [`sweep`] — points, settings, shards, and the parallel evaluation of a range of MDPs;
//! * [`summary`] — per-point statistics, `summary.json` and the stdout table;
//! * [`run`] — the output directory (chunked, atomic, resumable to read) and `merge`;
//! * [`search`] — hill climbing towards counterexamples.
//!
//! The verdict is the phase diagram's: [`crate::linear::growth_rate`], no second solver.
pub mod families;
pub mod run;
pub mod search;
pub mod summary;
pub mod sweep;
