//! For the plant database tests: a PostgreSQL server of their own (initdb + pg_ctl in a
//! temporary directory, 127.0.0.1 on a free port, password logins), stopped and removed
//! when dropped, even after a failed assertion; and bridge binaries replicating to it.
//! PostgreSQL refuses to run as root: as root, the server runs as the `postgres` user
//! (`runuser -u postgres --`) in a directory it owns.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The replicating role's password in the test server.
pub const PASSWORD: &str = "plant-test-pw-7f3a";
/// The superuser's password.
const SUPER_PASSWORD: &str = "super-test-pw-91c2";
/// The replicating role.
pub const ROLE: &str = "tcpcal";
/// The plant database.
pub const DB: &str = "plant";

/// A PostgreSQL server of the test's own.
pub struct Pg {
    pub dir: PathBuf,
    pub port: u16,
    bin: PathBuf,
    as_postgres: bool,
    /// Further server options (TLS).
    extra: String,
}

/// The directory of initdb and pg_ctl: on PATH, else Debian's /usr/lib/postgresql/N/bin.
fn pg_bin() -> PathBuf {
    if let Ok(out) = Command::new("sh")
        .args(["-c", "command -v initdb"])
        .output()
        && out.status.success()
    {
        let p = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        if let Some(d) = std::fs::canonicalize(&p)
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
        {
            return d;
        }
    }
    let mut versions: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .expect("PostgreSQL is installed (cargo xtask test installs Debian's postgresql)")
        .filter_map(|e| e.ok().map(|e| e.path().join("bin")))
        .filter(|p| p.join("initdb").is_file())
        .collect();
    versions.sort();
    versions.pop().expect("initdb in /usr/lib/postgresql/*/bin")
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl Pg {
    /// initdb in a fresh directory, start, and create the role and the database.
    pub async fn start(name: &str) -> Pg {
        Self::start_with(name, None).await
    }

    /// As [`Pg::start`], serving TLS with a self-signed certificate for 127.0.0.1 and
    /// localhost; returns the server and the certificate's PEM (the CA a client trusts).
    pub async fn start_tls(name: &str) -> (Pg, String) {
        let made = rcgen::generate_simple_self_signed(vec!["127.0.0.1".into(), "localhost".into()])
            .unwrap();
        let pem = made.cert.pem();
        let pg =
            Self::start_with(name, Some((pem.clone(), made.signing_key.serialize_pem()))).await;
        (pg, pem)
    }

    async fn start_with(name: &str, tls: Option<(String, String)>) -> Pg {
        let dir = std::env::temp_dir().join(format!("tcpcal-pg-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let as_postgres = Command::new("id")
            .arg("-u")
            .output()
            .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
        std::fs::write(dir.join("pw"), SUPER_PASSWORD).unwrap();
        let mut extra = String::new();
        if let Some((cert, key)) = &tls {
            use std::os::unix::fs::PermissionsExt;
            std::fs::write(dir.join("server.crt"), cert).unwrap();
            std::fs::write(dir.join("server.key"), key).unwrap();
            std::fs::set_permissions(
                dir.join("server.key"),
                std::fs::Permissions::from_mode(0o600),
            )
            .unwrap();
            extra = format!(
                " -c ssl=on -c ssl_cert_file={0}/server.crt -c ssl_key_file={0}/server.key",
                dir.display()
            );
        }
        if as_postgres {
            let ok = Command::new("chown")
                .args(["-R", "postgres:postgres"])
                .arg(&dir)
                .status()
                .unwrap()
                .success();
            assert!(ok, "chown the test directory to postgres");
        }
        let pg = Pg {
            dir,
            port: free_port(),
            bin: pg_bin(),
            as_postgres,
            extra,
        };
        let mut initdb = pg.cmd("initdb");
        initdb
            .arg("-D")
            .arg(pg.data())
            .args([
                "-U",
                "postgres",
                "--auth=scram-sha-256",
                "-E",
                "UTF8",
                "--no-sync",
            ])
            .arg(format!("--pwfile={}", pg.dir.join("pw").display()))
            .stdout(Stdio::null());
        assert!(initdb.status().unwrap().success(), "initdb");
        pg.start_server();
        let admin = pg.client("postgres", SUPER_PASSWORD, "postgres").await;
        for sql in [
            format!("CREATE ROLE {ROLE} LOGIN PASSWORD '{PASSWORD}'"),
            format!("CREATE DATABASE {DB} OWNER {ROLE}"),
        ] {
            admin.batch_execute(&sql).await.unwrap();
        }
        pg
    }

    fn data(&self) -> PathBuf {
        self.dir.join("data")
    }

    fn cmd(&self, tool: &str) -> Command {
        let exe = self.bin.join(tool);
        if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(exe);
            c
        } else {
            Command::new(exe)
        }
    }

    fn pg_ctl(&self, args: &[&str]) -> bool {
        self.cmd("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(args)
            .stdout(Stdio::null())
            .status()
            .unwrap()
            .success()
    }

    /// Starts the server (again) on the same port; waits until it accepts connections.
    pub fn start_server(&self) {
        let opts = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off{}",
            self.port,
            self.dir.display(),
            self.extra
        );
        let log = self.dir.join("server.log");
        assert!(
            self.pg_ctl(&[
                "-w",
                "-t",
                "60",
                "-o",
                &opts,
                "-l",
                &log.display().to_string(),
                "start"
            ]),
            "pg_ctl start"
        );
    }

    /// Stops the server (fast: open sessions are ended).
    pub fn stop_server(&self) {
        assert!(self.pg_ctl(&["-w", "-m", "fast", "stop"]), "pg_ctl stop");
    }

    /// The URL the bridges replicate with.
    pub fn url(&self, password: &str) -> String {
        format!("postgres://{ROLE}:{password}@127.0.0.1:{}/{DB}", self.port)
    }

    /// A client as `user` on `db`.
    pub async fn client(&self, user: &str, password: &str, db: &str) -> tokio_postgres::Client {
        let (client, conn) = tokio_postgres::connect(
            &format!(
                "host=127.0.0.1 port={} user={user} password={password} dbname={db}",
                self.port
            ),
            tokio_postgres::NoTls,
        )
        .await
        .unwrap();
        tokio::spawn(async move {
            let _ = conn.await;
        });
        client
    }

    /// A client of the plant database as the replicating role.
    pub async fn plant(&self) -> tokio_postgres::Client {
        self.client(ROLE, PASSWORD, DB).await
    }

    /// A superuser client of the plant database (to watch the bridges' sessions).
    pub async fn admin(&self) -> tokio_postgres::Client {
        self.client("postgres", SUPER_PASSWORD, DB).await
    }
}

impl Drop for Pg {
    fn drop(&mut self) {
        let _ = self
            .cmd("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(["-w", "-m", "immediate", "stop"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A bridge binary on the twin replicating to a plant database; killed on drop.
pub struct PlantBridge {
    pub child: Child,
    pub addr: SocketAddr,
    /// Its stdout and stderr lines.
    pub log: Arc<Mutex<Vec<String>>>,
}

impl Drop for PlantBridge {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl PlantBridge {
    /// Waits up to `limit` for a log line containing `needle`.
    pub async fn log_has(&self, needle: &str, limit: Duration) -> bool {
        let end = tokio::time::Instant::now() + limit;
        loop {
            if self.log.lock().unwrap().iter().any(|l| l.contains(needle)) {
                return true;
            }
            if tokio::time::Instant::now() >= end {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Everything it printed.
    pub fn output(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }
}

/// Writes `url` to a file for `--plant-db-file` (mode 600).
pub fn url_file(dir: &Path, url: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("plant-db.url");
    std::fs::write(&p, url).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// The bridge binary on the twin, history in `data`, replicating with the URL in
/// `url_file` as `cell`; `extra` further arguments.
pub fn spawn_bridge(data: &Path, url_file: &Path, cell: &str, extra: &[&str]) -> PlantBridge {
    let mut child = super::common::twin_bridge_command(data)
        .arg("--plant-db-file")
        .arg(url_file)
        .args(["--cell-name", cell])
        .args(extra)
        .env_remove("TCPCAL_PLANT_DB")
        .stderr(Stdio::piped())
        .spawn()
        .expect("start tcpcal-bridge");
    let log = Arc::new(Mutex::new(Vec::new()));
    let err = child.stderr.take().unwrap();
    {
        let log = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                log.lock().unwrap().push(line);
            }
        });
    }
    let out_log = log.clone();
    let addr = super::common::printed_address(child.stdout.take().unwrap(), move |line| {
        out_log.lock().unwrap().push(line);
    });
    PlantBridge { child, addr, log }
}

/// Waits (up to a minute) until the plant holds `want` records of `cell`; returns the count
/// it saw last (more than `want` fails at once: nothing may be doubled).
pub async fn wait_records(plant: &tokio_postgres::Client, cell: &str, want: i64) -> i64 {
    let end = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let n: i64 = plant
            .query_one("SELECT count(*) FROM records WHERE cell = $1", &[&cell])
            .await
            .map(|r| r.get(0))
            .unwrap_or(-1);
        assert!(
            n <= want,
            "{n} records of {cell} in the plant, more than the {want} made"
        );
        if n == want || tokio::time::Instant::now() >= end {
            return n;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
