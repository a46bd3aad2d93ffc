//! The plant database (issue 30): every cell's tool history in the PostgreSQL the plant
//! runs, written only by the bridges' replication and read by the plant page.
//!
//! The cell's SQLite file stays its source of truth ([`crate::store`]): a record is written
//! there first, with a globally unique id, and [`replicate`] sends it on in the
//! background; a calibration never waits on the plant. [`schema`] creates and migrates the
//! tables (versioned); [`read`] is what `tcpcal plant` shows.

pub mod read;
pub mod replicate;
pub mod schema;
pub mod tls;
pub mod url;

pub use replicate::{Cell, PlantStatus, Replication, spawn};
pub use schema::PlantError;
pub use url::{PLANT_DB_ENV, PlantDb};

/// This machine's host name (the default cell name), `None` when it cannot be read.
pub fn host_name() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}
