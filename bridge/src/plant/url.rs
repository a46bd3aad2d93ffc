//! The plant database's address: a `postgres://user:password@host:port/db` URL read from a
//! file or the environment (never the command line), and how it is shown without its
//! password.

use std::path::{Path, PathBuf};
use std::time::Duration;

/// The environment variable that may carry the URL instead of `--plant-db-file`.
pub const PLANT_DB_ENV: &str = "TCPCAL_PLANT_DB";

/// How long one connection attempt may take before the database counts as unreachable.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Whether the connection is encrypted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tls {
    /// Plain TCP (the URL asks for nothing, or `sslmode=disable`).
    Off,
    /// TLS with rustls, the server's certificate verified against `roots` (a PEM file, the
    /// URL's `sslrootcert=`), or the system's CA bundle when `None` (`sslmode=require`,
    /// `verify-ca`, `verify-full`: all verify the chain and the host name here).
    On {
        /// A PEM file of the trusted CAs.
        roots: Option<PathBuf>,
    },
}

/// A plant database to connect to.
#[derive(Clone)]
pub struct PlantDb {
    /// The driver's configuration (holds the password: never printed).
    pub config: tokio_postgres::Config,
    /// TLS or not.
    pub tls: Tls,
    /// `user@host:port/db`, for messages.
    pub shown: String,
    /// Where the URL came from (`--plant-db-file PATH` or `TCPCAL_PLANT_DB`), for messages.
    pub source: String,
}

impl std::fmt::Debug for PlantDb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantDb")
            .field("shown", &self.shown)
            .field("tls", &self.tls)
            .finish_non_exhaustive()
    }
}

/// Why the plant database's URL cannot be used (never quoting the URL: it holds a password).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum UrlError {
    /// The file cannot be read.
    #[error(
        "cannot read the plant database file {path}: {reason} (write postgres://user:password@host:port/db into it, one line, chmod 600)"
    )]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Both the file and the environment give one.
    #[error(
        "the plant database is given twice (--plant-db-file and {PLANT_DB_ENV}): give one and unset the other"
    )]
    Twice,
    /// Not a URL of the expected shape.
    #[error(
        "the plant database URL from {given_in} is not usable: {reason}; expected postgres://user:password@host:port/db"
    )]
    Shape {
        /// Where it came from.
        given_in: String,
        /// What is wrong (never the URL itself).
        reason: String,
    },
}

impl PlantDb {
    /// The plant database of `--plant-db-file` or `TCPCAL_PLANT_DB` (at most one), `None`
    /// when neither is given.
    pub fn from_file_or_env(file: Option<&Path>) -> Result<Option<Self>, UrlError> {
        let env = std::env::var(PLANT_DB_ENV)
            .ok()
            .filter(|v| !v.trim().is_empty());
        match (file, env) {
            (Some(_), Some(_)) => Err(UrlError::Twice),
            (Some(path), None) => {
                let text = std::fs::read_to_string(path).map_err(|e| UrlError::Read {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                })?;
                Self::parse(text.trim(), &format!("--plant-db-file {}", path.display())).map(Some)
            }
            (None, Some(url)) => Self::parse(url.trim(), PLANT_DB_ENV).map(Some),
            (None, None) => Ok(None),
        }
    }

    /// Reads `url` (`source`: where it came from, for messages).
    pub fn parse(url: &str, source: &str) -> Result<Self, UrlError> {
        let shape = |reason: &str| UrlError::Shape {
            given_in: source.to_string(),
            reason: reason.to_string(),
        };
        if !(url.starts_with("postgres://") || url.starts_with("postgresql://")) {
            return Err(shape("it does not start with postgres://"));
        }
        let (base, query) = url.split_once('?').unwrap_or((url, ""));
        let mut kept = Vec::new();
        let mut mode = None;
        let mut roots = None;
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            match pair.split_once('=') {
                Some(("sslmode", v)) => mode = Some(v.to_string()),
                Some(("sslrootcert", v)) => roots = Some(PathBuf::from(v)),
                _ => kept.push(pair),
            }
        }
        let tls = match mode.as_deref() {
            None | Some("disable" | "allow" | "prefer") => Tls::Off,
            Some("require" | "verify-ca" | "verify-full") => Tls::On { roots },
            Some(_) => {
                return Err(shape(
                    "sslmode must be disable, require, verify-ca or verify-full",
                ));
            }
        };
        let rebuilt = if kept.is_empty() {
            base.to_string()
        } else {
            format!("{base}?{}", kept.join("&"))
        };
        let mut config: tokio_postgres::Config = rebuilt
            .parse()
            .map_err(|_| shape("the driver cannot read it (check the @, : and / and percent-encode special characters of the password)"))?;
        config.connect_timeout(CONNECT_TIMEOUT);
        config.application_name("tcpcal-bridge");
        config.ssl_mode(match tls {
            Tls::Off => tokio_postgres::config::SslMode::Disable,
            Tls::On { .. } => tokio_postgres::config::SslMode::Require,
        });
        let user = config.get_user().unwrap_or("?").to_string();
        let db = config.get_dbname().unwrap_or(&user).to_string();
        let host = match config.get_hosts().first() {
            Some(tokio_postgres::config::Host::Tcp(h)) => h.clone(),
            Some(tokio_postgres::config::Host::Unix(p)) => p.display().to_string(),
            None => return Err(shape("it names no host")),
        };
        let port = config.get_ports().first().copied().unwrap_or(5432);
        Ok(Self {
            config,
            tls,
            shown: format!("{user}@{host}:{port}/{db}"),
            source: source.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_url_is_read_and_shown_without_its_password() {
        let db = PlantDb::parse(
            "postgres://tcpcal:s3cr%40t@plant-db:6543/plant?sslmode=require&sslrootcert=/etc/ca.pem",
            "test",
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(db.shown, "tcpcal@plant-db:6543/plant");
        assert_eq!(
            db.tls,
            Tls::On {
                roots: Some(PathBuf::from("/etc/ca.pem"))
            }
        );
        assert_eq!(db.config.get_password(), Some(&b"s3cr@t"[..]));
        assert!(!format!("{db:?}").contains("s3cr"));
        let plain =
            PlantDb::parse("postgres://u:p@127.0.0.1/x", "test").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(plain.tls, Tls::Off);
        assert_eq!(plain.shown, "u@127.0.0.1:5432/x");
    }

    #[test]
    fn a_bad_url_is_refused_without_quoting_it() {
        for bad in [
            "mysql://u:hunter2@h/db",
            "postgres://u:hunter2@h/db?sslmode=sometimes",
        ] {
            let e = PlantDb::parse(bad, "--plant-db-file f")
                .unwrap_err()
                .to_string();
            assert!(!e.contains("hunter2"), "{e}");
            assert!(e.contains("--plant-db-file f"), "{e}");
        }
    }
}
