//! Key expressions of the cell protocol. Every key of a cell is under
//! `switchpush/cells/{cell_id}/`; docs/cell-protocol.md has the table.

use crate::codec::CellError;

/// The prefix of every cell's keys.
pub const PREFIX: &str = "switchpush/cells";

/// Matches the descriptions of all cells, for discovery.
pub const ALL_DESCRIPTIONS: &str = "switchpush/cells/*/description";

/// Checks a cell id: 1 to 64 characters from `[A-Za-z0-9_-]`, so that it
/// is one chunk of a key expression and never a wildcard.
pub fn validate_cell_id(id: &str) -> Result<(), CellError> {
    if id.is_empty() || id.len() > 64 {
        return Err(CellError::invalid(
            "cell_id",
            format!("must be 1 to 64 characters, got {}", id.len()),
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(CellError::invalid(
            "cell_id",
            format!("{id:?} contains {c:?}; only letters, digits, '_' and '-' are allowed"),
        ));
    }
    Ok(())
}

/// The key expressions of one cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CellKeys {
    pub cell_id: String,
    /// `CellDescription`, cell → controllers, ≥ 1 Hz.
    pub description: String,
    /// `Heartbeat`, cell → controllers, every heartbeat period.
    pub heartbeat: String,
    /// `MocapSample`, cell → controllers, at the mocap rate.
    pub mocap: String,
    /// `PusherState`, cell → controllers.
    pub pusher_state: String,
    /// `PusherCommand`, controller → cell.
    pub command: String,
    /// `CellReset`, anyone → simulated cells only.
    pub reset: String,
    /// `CellClaim`, controller → cell (revision 3, exclusive control).
    pub claim: String,
}

impl CellKeys {
    pub fn new(cell_id: &str) -> Result<CellKeys, CellError> {
        validate_cell_id(cell_id)?;
        let k = |suffix: &str| format!("{PREFIX}/{cell_id}/{suffix}");
        Ok(CellKeys {
            cell_id: cell_id.to_string(),
            description: k("description"),
            heartbeat: k("heartbeat"),
            mocap: k("mocap/object"),
            pusher_state: k("pusher/state"),
            command: k("pusher/command"),
            reset: k("sim/reset"),
            claim: k("claim"),
        })
    }

    /// The cell id in a description key (`switchpush/cells/{id}/description`).
    pub fn cell_of(key: &str) -> Option<&str> {
        let rest = key.strip_prefix(PREFIX)?.strip_prefix('/')?;
        let (id, tail) = rest.split_once('/')?;
        (tail == "description" && validate_cell_id(id).is_ok()).then_some(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_cell() {
        let k = CellKeys::new("lab-1").unwrap();
        assert_eq!(k.mocap, "switchpush/cells/lab-1/mocap/object");
        assert_eq!(k.command, "switchpush/cells/lab-1/pusher/command");
        assert_eq!(k.reset, "switchpush/cells/lab-1/sim/reset");
        assert_eq!(k.claim, "switchpush/cells/lab-1/claim");
        assert_eq!(CellKeys::cell_of(&k.description), Some("lab-1"));
        assert_eq!(CellKeys::cell_of(&k.heartbeat), None);
    }

    #[test]
    fn wildcards_and_separators_are_refused() {
        for bad in ["", "a/b", "*", "**", "lab 1", "$x", &"x".repeat(65)] {
            let err = CellKeys::new(bad).unwrap_err().to_string();
            assert!(err.starts_with("cell_id:"), "{bad:?}: {err}");
        }
    }
}
