//! Where the cell's replication to the plant database stands, as the bridge tells every
//! page (issue 30): a wrong password or an unreachable server is said on the operator's
//! screen, not only in the bridge's log, while calibrations go on.

use serde::{Deserialize, Serialize};

/// The replication's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantDbState {
    /// Connecting for the first time.
    Connecting,
    /// Connected: every record the cell has is in the plant database (or on its way).
    Synced,
    /// Not reachable or not usable: records wait in the cell's own history.
    Down,
}

/// The replication's status for the page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantDbStatus {
    /// Where it stands.
    pub state: PlantDbState,
    /// The database as `user@host:port/db` (never the password).
    pub database: String,
    /// In words, with what to do when it is down.
    pub message: String,
}
