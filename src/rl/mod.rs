//! Deep RL: the replay buffer (agents, evaluation and runs join later).

pub mod buffer;
