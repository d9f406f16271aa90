//! One module per subcommand.

pub mod client;
pub mod common;
pub mod episode;
pub mod eval;
pub mod loadtest;
pub mod objects;
pub mod serve;
pub mod sim;
pub mod train;
pub mod worker;
