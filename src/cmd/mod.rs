//! One module per subcommand.

pub mod common;
pub mod episode;
pub mod eval;
pub mod objects;
pub mod sim;
pub mod train;
