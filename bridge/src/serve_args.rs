//! What every tcpcal server takes on its command line to be reached safely: TLS and the
//! secrets (tokens) that admit a page. One definition, flattened into `tcpcal-bridge` and
//! `tcpcal plant`, so both check and word them the same way.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use crate::tls::Tls;

/// TLS flags: PEM files, or a self-signed certificate made at start; plain HTTP off
/// loopback only when asked for by name.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TlsArgs {
    /// TLS certificate chain (PEM), with --tls-key: the page is served over https://.
    #[arg(
        long,
        value_name = "PATH",
        requires = "tls_key",
        conflicts_with = "tls_self_signed"
    )]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM) of --tls-cert.
    #[arg(long, value_name = "PATH", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// TLS with a self-signed certificate made at start (for the listen address, localhost
    /// and --tls-name); its SHA-256 fingerprint is printed for the supporter to compare.
    #[arg(long)]
    pub tls_self_signed: bool,
    /// A further name for the self-signed certificate (the PC's DNS name); repeatable.
    #[arg(long = "tls-name", value_name = "NAME")]
    pub tls_names: Vec<String>,
    /// Serve plain HTTP off loopback: everyone on the network can read the page and the
    /// tokens in transit. Only for a network you trust completely.
    #[arg(long)]
    pub insecure_plain_http: bool,
}

impl TlsArgs {
    /// Whether the flags ask for TLS at all.
    pub fn wants_tls(&self) -> bool {
        self.tls_cert.is_some() || self.tls_self_signed
    }

    /// Refuses plain HTTP off loopback unless `--insecure-plain-http`; `exposed` says what
    /// would travel in clear text ("the camera and the tokens").
    pub fn check_listen(&self, listen: SocketAddr, exposed: &str) -> Result<(), String> {
        if !listen.ip().is_loopback() && !self.wants_tls() && !self.insecure_plain_http {
            return Err(format!(
                "listening on {listen} in plain HTTP would send {exposed} over the network in clear text: give --tls-cert PATH --tls-key PATH, or --tls-self-signed (or, on a network you trust completely, --insecure-plain-http)"
            ));
        }
        Ok(())
    }

    /// The TLS the flags ask for (None: plain HTTP), its self-signed certificate naming
    /// localhost, the listen address and every --tls-name.
    pub fn tls(&self, listen: SocketAddr) -> Result<Option<Tls>, String> {
        match (&self.tls_cert, &self.tls_key, self.tls_self_signed) {
            (Some(cert), Some(key), _) => Tls::from_pem_files(cert, key).map(Some),
            (_, _, true) => {
                let mut names = vec!["localhost".to_string(), "127.0.0.1".to_string()];
                if !listen.ip().is_unspecified() {
                    names.push(listen.ip().to_string());
                }
                names.extend(self.tls_names.iter().cloned());
                names.dedup();
                Tls::self_signed(&names).map(Some)
            }
            _ => Ok(None),
        }
    }
}

/// Where a secret may come from: a file, an environment variable, and (only where the
/// caller allows it, with a warning) the command line.
pub struct SecretSource<'a> {
    /// What the secret is, in the operator's words ("operator token").
    pub what: &'a str,
    /// The flag naming its file ("--token-file").
    pub file_flag: &'a str,
    /// The file given, if any.
    pub file: Option<&'a Path>,
    /// The environment variable that may carry it.
    pub env: &'a str,
    /// The flag giving it on the command line ("" when there is none).
    pub cli_flag: &'a str,
    /// The value given on the command line, if any.
    pub cli: Option<&'a str>,
}

/// The secret from exactly one of its sources, or None when none is given.
pub fn secret(src: &SecretSource) -> Result<Option<String>, String> {
    let env = std::env::var_os(src.env);
    let given: Vec<&str> = [
        src.file.map(|_| src.file_flag),
        env.as_ref().map(|_| src.env),
        src.cli.map(|_| src.cli_flag),
    ]
    .into_iter()
    .flatten()
    .collect();
    let what = src.what;
    if given.len() > 1 {
        return Err(format!(
            "the {what} is given {} ways ({}): give exactly one ({} PATH or {}; unset the other)",
            given.len(),
            given.join(", "),
            src.file_flag,
            src.env
        ));
    }
    if let Some(path) = src.file {
        from_file(path, what).map(Some)
    } else if let Some(value) = env {
        let name = src.env;
        let token = value
            .into_string()
            .map_err(|_| format!("{name} is not valid UTF-8: set it to a printable token"))?;
        if token.trim().is_empty() {
            return Err(format!(
                "{name} is set but empty: set it to the {what} or unset it"
            ));
        }
        Ok(Some(token.trim().to_string()))
    } else if let Some(token) = src.cli {
        if token.is_empty() {
            return Err(format!("{} must not be empty", src.cli_flag));
        }
        eprintln!(
            "warning: {} is visible to other users of this machine (ps, /proc/PID/cmdline); prefer {} PATH or {}",
            src.cli_flag, src.file_flag, src.env
        );
        Ok(Some(token.to_string()))
    } else {
        Ok(None)
    }
}

/// The secret in `path` (its first line, trimmed), warning when others can read the file.
fn from_file(path: &Path, what: &str) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        format!(
            "cannot read the token file {}: {e} (write the {what} into it, one line)",
            path.display()
        )
    })?;
    warn_if_others_can_read(path);
    let token = text.trim();
    if token.is_empty() {
        return Err(format!(
            "the token file {} is empty: write the {what} into it (one line)",
            path.display()
        ));
    }
    Ok(token.to_string())
}

/// Warns when a token file can be read by other users than its owner.
fn warn_if_others_can_read(path: &Path) {
    use std::os::unix::fs::PermissionsExt;
    if let Ok(meta) = std::fs::metadata(path)
        && meta.permissions().mode() & 0o077 != 0
    {
        eprintln!(
            "warning: the token file {} can be read by other users: chmod 600 it",
            path.display()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tls_args(extra: &[&str]) -> Result<TlsArgs, clap::Error> {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            tls: TlsArgs,
        }
        let argv = std::iter::once("x").chain(extra.iter().copied());
        <Cli as clap::Parser>::try_parse_from(argv).map(|c| c.tls)
    }

    #[test]
    fn plain_http_off_loopback_is_refused_unless_asked_for_by_name() {
        let lan: SocketAddr = "192.0.2.7:8080".parse().unwrap();
        let local: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let none = tls_args(&[]).unwrap();
        let err = none.check_listen(lan, "the tokens").unwrap_err();
        assert!(err.contains("send the tokens over the network"), "{err}");
        assert!(err.contains("--tls-self-signed"), "{err}");
        assert!(none.check_listen(local, "the tokens").is_ok());
        let plain = tls_args(&["--insecure-plain-http"]).unwrap();
        assert!(plain.check_listen(lan, "the tokens").is_ok());
        let signed = tls_args(&["--tls-self-signed", "--tls-name", "cell-pc"]).unwrap();
        assert!(signed.check_listen(lan, "the tokens").is_ok());
        assert!(signed.tls(lan).unwrap().is_some());
    }

    #[test]
    fn a_certificate_needs_its_key_and_excludes_self_signed() {
        assert!(tls_args(&["--tls-cert", "c.pem"]).is_err());
        assert!(
            tls_args(&[
                "--tls-cert",
                "c.pem",
                "--tls-key",
                "k.pem",
                "--tls-self-signed"
            ])
            .is_err()
        );
        let files = tls_args(&[
            "--tls-cert",
            "/nonexistent/c.pem",
            "--tls-key",
            "/nonexistent/k.pem",
        ])
        .unwrap();
        assert!(files.wants_tls());
        assert!(files.tls("127.0.0.1:1".parse().unwrap()).is_err());
    }

    #[test]
    fn a_secret_file_that_is_empty_or_missing_says_what_to_write() {
        let dir = std::env::temp_dir().join(format!("tcpcal-secret-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let empty = dir.join("empty");
        std::fs::write(&empty, "\n").unwrap();
        let src = |file| SecretSource {
            what: "page token",
            file_flag: "--token-file",
            file,
            env: "TCPCAL_TEST_SECRET_UNSET_9F3",
            cli_flag: "",
            cli: None,
        };
        let err = secret(&src(Some(empty.as_path()))).unwrap_err();
        assert!(err.contains("is empty: write the page token"), "{err}");
        let missing = dir.join("missing");
        let err = secret(&src(Some(missing.as_path()))).unwrap_err();
        assert!(err.contains("cannot read the token file"), "{err}");
        let good = dir.join("good");
        std::fs::write(&good, "  s3cret \n").unwrap();
        assert_eq!(
            secret(&src(Some(good.as_path()))).unwrap().as_deref(),
            Some("s3cret")
        );
        assert_eq!(secret(&src(None)).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
