//! One module per subcommand.

pub mod episode;
pub mod objects;
pub mod sim;
