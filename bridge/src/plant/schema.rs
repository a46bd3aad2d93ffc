//! The plant database's schema, created and migrated by the bridges (versioned in
//! `tcpcal_schema`, like the cell's SQLite file in `user_version`), and connecting to it.
//!
//! Tables: `cells` (name, robot model, software, when last heard of), `tools` (each cell's
//! library), `records` (every record of every cell, once: its uid is the key; `origin` and
//! `local_id` are where it came from, the row id in the cell's file).

use tokio_postgres::error::SqlState;
use tokio_postgres::{Client, NoTls};

use super::tls::RustlsConnect;
use super::url::{PlantDb, Tls};

/// The schema this bridge writes and reads.
pub const PLANT_SCHEMA_VERSION: i32 = 1;

/// `MIGRATIONS[v]` brings a database from version `v` to `v + 1`.
const MIGRATIONS: &[&str] = &["
    CREATE TABLE cells (
        name TEXT PRIMARY KEY,
        robot_model TEXT NOT NULL,
        software TEXT NOT NULL,
        first_seen TIMESTAMPTZ NOT NULL DEFAULT now(),
        last_seen TIMESTAMPTZ NOT NULL DEFAULT now()
    );
    CREATE TABLE tools (
        cell TEXT NOT NULL REFERENCES cells (name),
        n SMALLINT NOT NULL CHECK (n BETWEEN 1 AND 16),
        name TEXT NOT NULL,
        tip TEXT NOT NULL,
        tolerance_mm DOUBLE PRECISION NOT NULL CHECK (tolerance_mm > 0),
        notes TEXT NOT NULL,
        PRIMARY KEY (cell, n)
    );
    CREATE TABLE records (
        uid TEXT PRIMARY KEY,
        cell TEXT NOT NULL REFERENCES cells (name),
        origin TEXT NOT NULL,
        local_id BIGINT NOT NULL,
        t_us BIGINT NOT NULL,
        kind TEXT NOT NULL,
        n SMALLINT,
        outcome TEXT NOT NULL,
        record JSONB NOT NULL,
        received_at TIMESTAMPTZ NOT NULL DEFAULT now(),
        UNIQUE (origin, local_id)
    );
    CREATE INDEX records_by_tool ON records (cell, n, t_us);
"];

/// Why the plant database cannot be used now; each says what to do. The bridge keeps
/// recording in its own file and tries again.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// No connection (refused, timed out, no route, name not found).
    #[error(
        "the plant database {shown} is unreachable ({reason}): check that the server runs and the host and port in {given_in}"
    )]
    Unreachable {
        /// `user@host:port/db`.
        shown: String,
        /// Where the URL came from.
        given_in: String,
        /// The driver's words.
        reason: String,
    },
    /// The server refused the role or its password.
    #[error(
        "the plant database {shown} refused the login ({reason}): check the user and password in {given_in}"
    )]
    Login {
        /// `user@host:port/db`.
        shown: String,
        /// Where the URL came from.
        given_in: String,
        /// The server's words.
        reason: String,
    },
    /// The database named in the URL does not exist.
    #[error(
        "the plant database {shown} does not exist: create it (CREATE DATABASE ... OWNER ...) or fix the name in {given_in}"
    )]
    NoDatabase {
        /// `user@host:port/db`.
        shown: String,
        /// Where the URL came from.
        given_in: String,
    },
    /// TLS set-up or handshake failed (CA file, certificate not trusted, name mismatch).
    #[error(
        "TLS to the plant database {shown} failed ({reason}): give its CA with sslrootcert=PATH in the URL, or check the server's certificate"
    )]
    Tls {
        /// `user@host:port/db`.
        shown: String,
        /// Why.
        reason: String,
    },
    /// The schema is newer than this bridge knows.
    #[error(
        "the plant database {shown} has schema version {found}, newer than this bridge's {PLANT_SCHEMA_VERSION}: update tcpcal-bridge"
    )]
    NewerSchema {
        /// `user@host:port/db`.
        shown: String,
        /// Its version.
        found: i32,
    },
    /// The cell's own history cannot be read (see the bridge's tool history errors).
    #[error("the cell's own history cannot be read for the plant database: {0}")]
    History(String),
    /// Any other database error (permissions, a full disk, a lost connection).
    #[error("the plant database {shown}: {reason}")]
    Sql {
        /// `user@host:port/db`.
        shown: String,
        /// The server's words.
        reason: String,
    },
}

impl PlantError {
    /// The error of `e` on the database `db`.
    pub fn of(db: &PlantDb, e: &tokio_postgres::Error) -> Self {
        let shown = db.shown.clone();
        let given_in = db.source.clone();
        let reason = match e.as_db_error() {
            Some(d) => d.message().to_string(),
            None => {
                let mut text = e.to_string();
                let mut cause = std::error::Error::source(e);
                while let Some(c) = cause {
                    text = format!("{text}: {c}");
                    cause = c.source();
                }
                text
            }
        };
        let tls_failed = db.tls != Tls::Off && reason.to_lowercase().contains("tls");
        match e.code() {
            Some(c)
                if *c == SqlState::INVALID_PASSWORD
                    || *c == SqlState::INVALID_AUTHORIZATION_SPECIFICATION =>
            {
                PlantError::Login {
                    shown,
                    given_in,
                    reason,
                }
            }
            Some(c) if *c == SqlState::INVALID_CATALOG_NAME => {
                PlantError::NoDatabase { shown, given_in }
            }
            Some(_) => PlantError::Sql { shown, reason },
            None if tls_failed => PlantError::Tls { shown, reason },
            None => PlantError::Unreachable {
                shown,
                given_in,
                reason,
            },
        }
    }
}

/// Connects to `db` (the connection is driven by a task of its own, ended with the client).
pub async fn connect(db: &PlantDb) -> Result<Client, PlantError> {
    match &db.tls {
        Tls::Off => {
            let (client, conn) = db
                .config
                .connect(NoTls)
                .await
                .map_err(|e| PlantError::of(db, &e))?;
            tokio::spawn(async move {
                let _ = conn.await;
            });
            Ok(client)
        }
        Tls::On { roots } => {
            let tls = RustlsConnect::new(roots.as_deref()).map_err(|reason| PlantError::Tls {
                shown: db.shown.clone(),
                reason,
            })?;
            let (client, conn) = db
                .config
                .connect(tls)
                .await
                .map_err(|e| PlantError::of(db, &e))?;
            tokio::spawn(async move {
                let _ = conn.await;
            });
            Ok(client)
        }
    }
}

/// Brings the schema up to date (bridges starting together take turns: an advisory lock).
pub async fn migrate(client: &mut Client, db: &PlantDb) -> Result<(), PlantError> {
    let err = |e: tokio_postgres::Error| PlantError::of(db, &e);
    let tx = client.transaction().await.map_err(err)?;
    tx.execute("SELECT pg_advisory_xact_lock(7030)", &[])
        .await
        .map_err(err)?;
    tx.batch_execute("CREATE TABLE IF NOT EXISTS tcpcal_schema (version INTEGER NOT NULL)")
        .await
        .map_err(err)?;
    let found: i32 = match tx
        .query_opt("SELECT version FROM tcpcal_schema", &[])
        .await
        .map_err(err)?
    {
        Some(row) => row.get(0),
        None => {
            tx.execute("INSERT INTO tcpcal_schema (version) VALUES (0)", &[])
                .await
                .map_err(err)?;
            0
        }
    };
    if found > PLANT_SCHEMA_VERSION {
        return Err(PlantError::NewerSchema {
            shown: db.shown.clone(),
            found,
        });
    }
    for sql in MIGRATIONS.iter().skip(found.max(0) as usize) {
        tx.batch_execute(sql).await.map_err(err)?;
    }
    tx.execute(
        "UPDATE tcpcal_schema SET version = $1",
        &[&PLANT_SCHEMA_VERSION],
    )
    .await
    .map_err(err)?;
    tx.commit().await.map_err(err)
}

/// The schema version of the database (0 when it has none yet).
pub async fn version(client: &Client, db: &PlantDb) -> Result<i32, PlantError> {
    let exists: bool = client
        .query_one("SELECT to_regclass('tcpcal_schema') IS NOT NULL", &[])
        .await
        .map_err(|e| PlantError::of(db, &e))?
        .get(0);
    if !exists {
        return Ok(0);
    }
    Ok(client
        .query_opt("SELECT version FROM tcpcal_schema", &[])
        .await
        .map_err(|e| PlantError::of(db, &e))?
        .map_or(0, |r| r.get(0)))
}
