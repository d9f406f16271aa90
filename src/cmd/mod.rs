//! One module per subcommand.

pub mod cell_check;
pub mod cell_sim;
pub mod client;
pub mod common;
pub mod embedded;
pub mod episode;
pub mod eval;
pub mod live;
pub mod live_eval;
pub mod loadtest;
pub mod objects;
pub mod repro;
pub mod serve;
pub mod sim;
pub mod soak;
pub mod train;
pub mod train_ddpg;
pub mod worker;
