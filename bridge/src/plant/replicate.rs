//! The background task that sends the cell's history to the plant database: what the plant
//! does not have yet, in row order, in transactions of [`BATCH`] records, each record
//! inserted once whatever happens (its uid is the key: `ON CONFLICT DO NOTHING`). The plant
//! says how far it has this file's rows (`max(local_id)` of its origin), so a bridge killed
//! mid-batch, or a batch whose commit was lost with the connection, is sent again and
//! stored once. While the database is down the task waits (doubling up to [`BACKOFF_MAX`])
//! and tries again; the cell records in its own file meanwhile and never waits on this.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio_postgres::Client;

use super::schema::{self, PlantError};
use super::url::PlantDb;
use crate::hub::Hub;
use crate::store::{Replica, Store};
use tcpcal_protocol::ServerMessage;
use tcpcal_protocol::ToolInfo;
use tcpcal_protocol::plant::{PlantDbState, PlantDbStatus};

/// Records sent in one transaction.
pub const BATCH: u32 = 200;
/// First wait after a failure.
pub const BACKOFF_MIN: Duration = Duration::from_millis(500);
/// Longest wait between attempts while the database stays down.
pub const BACKOFF_MAX: Duration = Duration::from_secs(30);
/// How often an idle connection says the cell is alive (and finds out that it is lost).
pub const HEARTBEAT: Duration = Duration::from_secs(10);

/// The cell as the plant knows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cell {
    /// `--cell-name` (default: the host name).
    pub name: String,
    /// The robot model it runs (`--robot-model`'s name).
    pub robot_model: String,
}

/// Where the replication stands.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantStatus {
    /// Connecting for the first time.
    Connecting,
    /// Connected; every record up to `sent_up_to` (a row id of the cell's file) is in the plant.
    Synced {
        /// The newest row id the plant has.
        sent_up_to: i64,
    },
    /// Not reachable or not usable; records wait in the cell's file.
    Down {
        /// Why, and what to do.
        error: PlantError,
        /// When the next attempt is made.
        retry_in: Duration,
    },
}

/// The running replication: its status as it changes.
#[derive(Debug, Clone)]
pub struct Replication {
    /// The newest status.
    pub status: watch::Receiver<PlantStatus>,
}

impl PlantStatus {
    /// The status as the pages are told it, for the database shown as `shown`.
    pub fn for_page(&self, shown: &str) -> PlantDbStatus {
        let (state, message) = match self {
            PlantStatus::Connecting => (
                PlantDbState::Connecting,
                format!("connecting to the plant database {shown}"),
            ),
            PlantStatus::Synced { sent_up_to } => (
                PlantDbState::Synced,
                format!(
                    "replicating to the plant database {shown} (the plant has this cell's records up to row {sent_up_to})"
                ),
            ),
            PlantStatus::Down { error, .. } => (
                PlantDbState::Down,
                format!(
                    "{error}; calibrations go on and are kept in the cell's history, sent when the database is back (retrying up to every {} s)",
                    BACKOFF_MAX.as_secs()
                ),
            ),
        };
        PlantDbStatus {
            state,
            database: shown.to_string(),
            message,
        }
    }
}

impl Replication {
    /// Tells every client of `hub` (and the session log) each change of the status, from
    /// now on; the receiver holds the newest, for the greeting of a page that connects later.
    pub fn publish_to(&self, hub: Arc<Hub>, shown: String) -> watch::Receiver<PlantDbStatus> {
        let mut status = self.status.clone();
        let (tx, rx) = watch::channel(status.borrow().for_page(&shown));
        tokio::spawn(async move {
            loop {
                let now = status.borrow_and_update().for_page(&shown);
                // A retry that fails the same way again is no news.
                if *tx.borrow() != now {
                    hub.publish(&ServerMessage::PlantDb {
                        status: now.clone(),
                    });
                    tx.send_replace(now);
                }
                if status.changed().await.is_err() {
                    return;
                }
            }
        });
        rx
    }
}

/// Starts replicating `store` to `db` as `cell` (inside a tokio runtime); status changes
/// are printed to stderr (the password never: messages show `user@host:port/db`).
pub fn spawn(store: Arc<Store>, db: PlantDb, cell: Cell) -> Replication {
    let (tx, status) = watch::channel(PlantStatus::Connecting);
    tokio::spawn(run(store, db, cell, tx));
    Replication { status }
}

async fn run(store: Arc<Store>, db: PlantDb, cell: Cell, status: watch::Sender<PlantStatus>) {
    let mut backoff = BACKOFF_MIN;
    let mut last_error: Option<PlantError> = None;
    loop {
        let e = match session(&store, &db, &cell, &status, &mut backoff).await {
            Ok(never) => match never {},
            Err(e) => e,
        };
        if last_error.as_ref() != Some(&e) {
            eprintln!(
                "plant database: {e}; the cell goes on recording in its own history and sends it when the database is back (retrying up to every {} s)",
                BACKOFF_MAX.as_secs()
            );
        }
        last_error = Some(e.clone());
        status.send_replace(PlantStatus::Down {
            error: e,
            retry_in: backoff,
        });
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(BACKOFF_MAX);
    }
}

/// An uninhabited type: a session only ends with an error.
enum Never {}

/// One connection: set up, then send until something fails.
async fn session(
    store: &Arc<Store>,
    db: &PlantDb,
    cell: &Cell,
    status: &watch::Sender<PlantStatus>,
    backoff: &mut Duration,
) -> Result<Never, PlantError> {
    let err = |e: tokio_postgres::Error| PlantError::of(db, &e);
    let mut client = schema::connect(db).await?;
    schema::migrate(&mut client, db).await?;
    let origin = blocking(store, Store::origin).await.map_err(local)?;
    client
        .execute(
            "INSERT INTO cells (name, robot_model, software) VALUES ($1, $2, $3)
             ON CONFLICT (name) DO UPDATE SET robot_model = $2, software = $3, last_seen = now()",
            &[&cell.name, &cell.robot_model, &env!("CARGO_PKG_VERSION")],
        )
        .await
        .map_err(err)?;
    let mut sent_up_to: i64 = client
        .query_one(
            "SELECT coalesce(max(local_id), 0) FROM records WHERE origin = $1",
            &[&origin],
        )
        .await
        .map_err(err)?
        .get(0);
    eprintln!(
        "plant database: replicating to {} as cell {:?} ({} of this cell's records there)",
        db.shown, cell.name, sent_up_to
    );
    *backoff = BACKOFF_MIN;
    status.send_replace(PlantStatus::Synced { sent_up_to });
    let mut tools_sent: Option<Vec<ToolInfo>> = None;
    loop {
        let tools = blocking(store, Store::tools).await.map_err(local)?;
        if tools_sent.as_ref() != Some(&tools) {
            send_tools(&mut client, &cell.name, &tools)
                .await
                .map_err(err)?;
            tools_sent = Some(tools);
        }
        let batch = blocking(store, move |s| s.replicas_after(sent_up_to, BATCH))
            .await
            .map_err(local)?;
        if let Some(last) = batch.last() {
            let last = last.record.id;
            send_batch(&mut client, &cell.name, &origin, &batch)
                .await
                .map_err(err)?;
            sent_up_to = last;
            status.send_replace(PlantStatus::Synced { sent_up_to });
            continue;
        }
        // Nothing to send: wait for the next record, saying now and then that the cell lives.
        if tokio::time::timeout(HEARTBEAT, store.changed().notified())
            .await
            .is_err()
        {
            client
                .execute(
                    "UPDATE cells SET last_seen = now() WHERE name = $1",
                    &[&cell.name],
                )
                .await
                .map_err(err)?;
        }
    }
}

/// The cell's tool library, as it is now.
async fn send_tools(
    client: &mut Client,
    cell: &str,
    tools: &[ToolInfo],
) -> Result<(), tokio_postgres::Error> {
    let tx = client.transaction().await?;
    for t in tools {
        let n = i16::from(t.n);
        tx.execute(
            "INSERT INTO tools (cell, n, name, tip, tolerance_mm, notes) VALUES ($1, $2, $3, $4, $5, $6)
             ON CONFLICT (cell, n) DO UPDATE SET name = $3, tip = $4, tolerance_mm = $5, notes = $6",
            &[&cell, &n, &t.name, &t.tip, &t.tolerance_mm, &t.notes],
        )
        .await?;
    }
    tx.commit().await
}

/// One batch in one transaction: all of it is in the plant afterwards, or none of it is new.
async fn send_batch(
    client: &mut Client,
    cell: &str,
    origin: &str,
    batch: &[Replica],
) -> Result<(), tokio_postgres::Error> {
    let tx = client.transaction().await?;
    let insert = tx
        .prepare(
            "INSERT INTO records (uid, cell, origin, local_id, t_us, kind, n, outcome, record)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT DO NOTHING",
        )
        .await?;
    for r in batch {
        let rec = &r.record;
        let json = serde_json::to_value(rec).unwrap_or_default();
        let kind = json["kind"].as_str().unwrap_or_default().to_string();
        let outcome = json["outcome"].as_str().unwrap_or_default().to_string();
        let n = rec.n.map(i16::from);
        tx.execute(
            &insert,
            &[
                &r.uid, &cell, &origin, &rec.id, &rec.t_us, &kind, &n, &outcome, &json,
            ],
        )
        .await?;
    }
    tx.commit().await
}

/// Runs `f` on the store off the async threads.
async fn blocking<T: Send + 'static>(
    store: &Arc<Store>,
    f: impl FnOnce(&Store) -> Result<T, crate::store::StoreError> + Send + 'static,
) -> Result<T, String> {
    let store = store.clone();
    tokio::task::spawn_blocking(move || f(&store).map_err(|e| e.to_string()))
        .await
        .map_err(|e| e.to_string())?
}

/// A failure reading the cell's own file, as the replication reports it.
fn local(e: String) -> PlantError {
    PlantError::History(e)
}
