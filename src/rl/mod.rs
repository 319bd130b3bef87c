//! Deep RL: the replay buffer, the agents (DDPG, TD3, SAC with BatchNorm / LayerNorm /
//! CrossNorm / CrossRenorm critics), presets, evaluation, training runs and checkpoints.

pub mod agent;
pub mod buffer;
pub mod checkpoint;
pub mod critic;
pub mod ddpg;
pub mod eval;
pub mod evaluations;
pub mod features;
pub mod fixed_buffer;
pub mod presets;
pub mod sac;
pub mod td3;
pub mod train;
pub mod update;
