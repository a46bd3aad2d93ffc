//! `tcpcal-bridge`: serves the tcpcal browser app and its WebSocket on one port.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use tcpcal_bridge::serve_args::{SecretSource, TlsArgs, secret};
use tcpcal_bridge::{Config, serve};
use tokio::signal::unix::{Signal, SignalKind, signal};

/// Serves the tcpcal browser app, relays robot commands and streams camera frames.
#[derive(Parser, Debug)]
#[command(name = "tcpcal-bridge", version, about)]
struct Args {
    /// Address to listen on. 127.0.0.1 keeps the bridge private to this machine;
    /// any other address requires an operator token (--token-file or TCPCAL_TOKEN) and
    /// TLS (--tls-cert/--tls-key or --tls-self-signed) or --insecure-plain-http.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    #[command(flatten)]
    tls: TlsArgs,
    /// Directory of the browser app (index.html, pkg/).
    #[arg(long, default_value = "web")]
    web_dir: PathBuf,
    /// File holding the operator token (one line; keep it chmod 600). The token may also
    /// come from the environment variable TCPCAL_TOKEN; a random one is made and printed
    /// when neither (nor --token) is given.
    #[arg(long, value_name = "PATH")]
    token_file: Option<PathBuf>,
    /// Operator token on the command line: visible to every user of this machine (ps,
    /// /proc/PID/cmdline); prefer --token-file or TCPCAL_TOKEN.
    #[arg(long)]
    token: Option<String>,
    /// File holding the observer link's token (one line): a page opened with
    /// `#observer=TOKEN` may watch from another machine. It may also come from
    /// TCPCAL_OBSERVER_TOKEN; a random one is made when neither is given. The operator's
    /// page shows the link and can revoke it.
    #[arg(long, value_name = "PATH")]
    observer_token_file: Option<PathBuf>,
    /// Require the observer link from pages on this machine too (a shared PC where other
    /// users must not watch); by default only pages from other machines need it.
    #[arg(long)]
    observer_link_everywhere: bool,
    /// Most connections (HTTP and WebSocket) served at once; more get 503.
    #[arg(long, default_value_t = tcpcal_bridge::DEFAULT_MAX_CONNECTIONS)]
    max_connections: usize,
    /// Further allowed Origins for the WebSocket (e.g. http://cell-pc:8080); repeatable.
    #[arg(long = "allow-origin")]
    allow_origin: Vec<String>,
    /// Robot: `sim` (the digital twin, in-process) or `kvp://HOST:7000` (KUKAVARPROXY on a
    /// KR C4, or `tcpcal krc-sim`).
    #[arg(long, default_value = "sim")]
    robot: String,
    /// Robot model: a shipped name (kr6_r700_sixx, kr6_r900_sixx, kr10_r1100_sixx, kr16_2,
    /// kr210_r2700_extra) or the path of a NAME.opw.json with NAME.urdf next to it. The
    /// twin simulates it, the motion check uses it, and a controller whose $ROBNAME[] /
    /// $TRAFONAME[] name another arm is never moved.
    #[arg(long = "robot-model", value_name = "NAME|FILE", default_value = tcpcal_robot::DEFAULT_MODEL)]
    robot_model: String,
    /// Camera: `sim` (twin camera), `pattern[:WxH]`, `folder:DIR`, `v4l:/dev/videoN`
    /// (feature v4l), `gige:ADDRESS` (feature gige), or `none`.
    #[arg(long, default_value = "sim")]
    camera: String,
    /// What is known of the camera's response, told to the detector of the backlight check
    /// and of the calibration after it (while the check changed no setting it depends on):
    /// `linear`, `gain:1.6` (clipped), `gamma:0.45`, `gamma:0.45,gain:1.3`, or the JSON of
    /// `tcpcal detect --camera-response`. Without it the response is estimated per image.
    #[arg(long, value_name = "RESPONSE", value_parser = parse_camera_response)]
    camera_response: Option<tcpcal_vision::CameraResponse>,
    /// Frame rate of the sim, pattern and folder sources (and requested from GigE cameras).
    #[arg(long, default_value_t = tcpcal_bridge::camera::DEFAULT_FPS)]
    camera_fps: f64,
    /// Binning of the frames sent to observers (1: full resolution, 2: half size, ...).
    #[arg(long, default_value_t = tcpcal_bridge::camera::DEFAULT_OBSERVER_BINNING)]
    observer_binning: u8,
    /// Most one observer's live view may cost, kbit/s: observers get JPEG frames whose
    /// quality and rate the bridge adapts to what each one's link carries, up to this
    /// (the operator's page always gets every frame lossless).
    #[arg(long, default_value_t = tcpcal_bridge::camera::live::DEFAULT_OBSERVER_MAX_KBPS)]
    observer_max_kbps: u32,
    /// Session log directory: JSON lines of every command, reply, state and result.
    #[arg(long)]
    session_dir: Option<PathBuf>,
    /// Directory of the tool library and history (tcpcal.sqlite): every calibration, check
    /// and controller write. Default: `tcpcal-data` beside --session-dir; without either,
    /// no history is kept.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// File holding the plant database's URL, `postgres://user:password@host:port/db`
    /// (add `?sslmode=require` for TLS, `&sslrootcert=CA.pem` for its CA; keep the file
    /// chmod 600): the tool history is replicated there in the background. It may also
    /// come from TCPCAL_PLANT_DB. Needs a tool history (--data-dir or --session-dir).
    #[arg(long, value_name = "PATH")]
    plant_db_file: Option<PathBuf>,
    /// The cell's name in the plant database (default: the host name).
    #[arg(long, value_name = "NAME")]
    cell_name: Option<String>,
    /// With --session-dir: days the session log's files are kept (archived records files
    /// `session-*.jsonl` and `frames/*.png` inside it; the oldest go first).
    #[arg(long, default_value_t = tcpcal_bridge::log::retention::DEFAULT_RETENTION_DAYS)]
    session_retention_days: u32,
    /// With --session-dir: size cap of the session log's files together, MB; beyond it the
    /// oldest go first. Nothing outside --session-dir is pruned, and never the tool history.
    #[arg(long, default_value_t = tcpcal_bridge::log::retention::DEFAULT_MAX_MB)]
    session_log_max_mb: u64,
    /// With --session-dir: also save the first frame after every completed move as PNG.
    #[arg(long)]
    log_frames: bool,
    /// JSON file with the motion check (robot crate MotionConfig: limits, max_step_mm,
    /// max_step_deg, workspace {min_mm, max_mm}, ...); defaults suit the calibration cell.
    #[arg(long)]
    motion_config: Option<PathBuf>,
    /// Seed of the twin's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run this twin cell (a `cells/*.json` description) instead of the default one; needs
    /// `--robot sim` (and `--camera sim` to see it).
    #[arg(long, value_name = "FILE")]
    cell: Option<PathBuf>,
    /// Serve GET /test/ground-truth and /test/move-log (twin only, for end-to-end tests).
    #[arg(long)]
    test_hooks: bool,
    /// How fast the twin's robot runs against the wall clock (1 real time, up to 10), for
    /// tests that only wait for its moves.
    #[arg(long, default_value_t = 1.0, value_parser = parse_twin_speed)]
    twin_speed: f64,
}

/// `--camera-response`: a response in short form or JSON, its parameters checked.
fn parse_camera_response(text: &str) -> Result<tcpcal_vision::CameraResponse, String> {
    tcpcal_bridge::camera::response_arg::parse_response(text).map_err(|e| e.to_string())
}

/// `--twin-speed`: a factor from 0.1 to 10.
fn parse_twin_speed(text: &str) -> Result<f64, String> {
    let speed: f64 = text
        .parse()
        .map_err(|_| format!("{text:?} is not a number: give a factor such as 4"))?;
    if (0.1..=10.0).contains(&speed) {
        Ok(speed)
    } else {
        Err(format!("{speed} is outside 0.1..10 (1 is real time)"))
    }
}

/// A `--motion-config` file on top of the model's motion check: the fields the file gives
/// replace the model's (limits, workspace, steps, ...); the kinematics are always the model's.
fn motion_config_for(
    model: &tcpcal_robot::RobotModel,
    text: &str,
) -> Result<tcpcal_bridge::MotionConfig, String> {
    let mut merged = serde_json::to_value(model.motion_config()).map_err(|e| e.to_string())?;
    let file: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let (Some(base), serde_json::Value::Object(fields)) = (merged.as_object_mut(), file) else {
        return Err("expected a JSON object".into());
    };
    for (key, value) in fields {
        if key == "kinematics" {
            return Err(
                "the kinematics come from --robot-model, not from the motion configuration".into(),
            );
        }
        base.insert(key, value);
    }
    let mut config: tcpcal_bridge::MotionConfig =
        serde_json::from_value(merged).map_err(|e| e.to_string())?;
    config.kinematics = model.kinematics;
    Ok(config)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(2);
        }
    };
    let result = runtime.block_on(run(args));
    // Tasks of connections still open are dropped; a blocked camera read does not hold
    // the exit up for longer than this.
    runtime.shutdown_timeout(SHUTDOWN_GRACE);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Reads and checks a cell description (`--cell FILE`).
fn load_cell(path: &Path) -> Result<tcpcal_sim::CellConfig, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read the cell file {}: {e}", path.display()))?;
    tcpcal_sim::CellDesc::from_json(&text)
        .and_then(|d| d.to_config())
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// Least `--observer-max-kbps`: below it even a small live view takes seconds a frame.
const MIN_OBSERVER_KBPS: u32 = 100;

/// How long the exit waits for blocking tasks (camera reads, log writes) to end.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

/// The environment variable that may carry the operator token.
const TOKEN_ENV: &str = "TCPCAL_TOKEN";
/// The environment variable that may carry the observer link's token.
const OBSERVER_TOKEN_ENV: &str = "TCPCAL_OBSERVER_TOKEN";

/// The operator token from --token-file, TCPCAL_TOKEN or --token (at most one of them),
/// or None when none is given.
fn operator_token(args: &Args) -> Result<Option<String>, String> {
    secret(&SecretSource {
        what: "operator token",
        file_flag: "--token-file",
        file: args.token_file.as_deref(),
        env: TOKEN_ENV,
        cli_flag: "--token",
        cli: args.token.as_deref(),
    })
}

/// The observer link's token from --observer-token-file or TCPCAL_OBSERVER_TOKEN (never
/// the command line), or None when none is given.
fn observer_token(args: &Args) -> Result<Option<String>, String> {
    secret(&SecretSource {
        what: "observer token",
        file_flag: "--observer-token-file",
        file: args.observer_token_file.as_deref(),
        env: OBSERVER_TOKEN_ENV,
        cli_flag: "",
        cli: None,
    })
}

/// Waits for SIGINT (Ctrl-C) or SIGTERM and names the one that came.
async fn stop_signal(signals: (Signal, Signal)) -> &'static str {
    let (mut term, mut int) = signals;
    tokio::select! {
        _ = int.recv() => "SIGINT",
        _ = term.recv() => "SIGTERM",
    }
}

/// The operator token (given, or made) and the observer link's (given, or made; never the
/// operator's).
fn tokens(given_token: Option<String>, args: &Args) -> Result<(String, String), String> {
    let token = match given_token {
        Some(t) => t,
        None => tcpcal_bridge::random_token()
            .map_err(|e| format!("cannot make an operator token: {e}"))?,
    };
    let observer_token = match observer_token(args)? {
        Some(t) if t == token => {
            return Err(
                "the observer token equals the operator token: give observers their own".into(),
            );
        }
        Some(t) => t,
        None => tcpcal_bridge::random_token()
            .map_err(|e| format!("cannot make an observer token: {e}"))?,
    };
    Ok((token, observer_token))
}

/// Starts replicating the tool history to the plant database when one is given; its status
/// goes to every page as it changes.
fn start_plant(
    args: &Args,
    services: &tcpcal_bridge::Services,
    model: &tcpcal_robot::RobotModel,
) -> Result<Option<PlantStatusRx>, String> {
    use tcpcal_bridge::plant;
    let Some(db) = plant::PlantDb::from_file_or_env(args.plant_db_file.as_deref())
        .map_err(|e| e.to_string())?
    else {
        return Ok(None);
    };
    if let Some(path) = &args.plant_db_file {
        use std::os::unix::fs::PermissionsExt;
        if std::fs::metadata(path).is_ok_and(|m| m.permissions().mode() & 0o077 != 0) {
            eprintln!(
                "warning: the plant database file {} (it holds a password) can be read by other users: chmod 600 it",
                path.display()
            );
        }
    }
    let Some(store) = services.store.clone() else {
        return Err("the plant database replicates the tool history: give --data-dir DIR (or --session-dir) to keep one".into());
    };
    let name = match &args.cell_name {
        Some(n) if n.trim().is_empty() => return Err("--cell-name must not be empty".into()),
        Some(n) => n.trim().to_string(),
        None => plant::host_name()
            .ok_or("cannot read the host name: give the cell's name with --cell-name")?,
    };
    println!("plant database: {} as cell {name:?}", db.shown);
    let shown = db.shown.clone();
    let replication = plant::spawn(
        store,
        db,
        plant::Cell {
            name,
            robot_model: model.name.clone(),
        },
    );
    Ok(Some(replication.publish_to(services.hub.clone(), shown)))
}

/// The plant replication's status as the pages are told it.
type PlantStatusRx = tokio::sync::watch::Receiver<tcpcal_protocol::plant::PlantDbStatus>;

/// The numeric flags' bounds, with what to give instead.
fn check_limits(args: &Args) -> Result<(), String> {
    if args.observer_binning == 0 {
        return Err("--observer-binning must be at least 1".into());
    }
    if args.session_retention_days == 0 || args.session_log_max_mb == 0 {
        return Err(
            "--session-retention-days and --session-log-max-mb must be at least 1 (without --session-dir no log is kept)".into(),
        );
    }
    if args.observer_max_kbps < MIN_OBSERVER_KBPS {
        return Err(format!(
            "--observer-max-kbps must be at least {MIN_OBSERVER_KBPS}: below it even a small live view takes seconds a frame"
        ));
    }
    Ok(())
}

async fn run(args: Args) -> Result<(), String> {
    args.tls
        .check_listen(args.listen, "the camera and the tokens")?;
    let tls = args.tls.tls(args.listen)?;
    let given_token = operator_token(&args)?;
    if !args.listen.ip().is_loopback() && given_token.is_none() {
        return Err(format!(
            "listening on {} exposes the robot to the network: give a secret operator token with --token-file PATH or {TOKEN_ENV}",
            args.listen
        ));
    }
    if args.max_connections == 0 {
        return Err("--max-connections must be at least 1".into());
    }
    if !args.web_dir.join("index.html").is_file() {
        return Err(format!(
            "{} has no index.html: pass --web-dir pointing at the web/ folder of tcpcal (or use `cargo xtask run`)",
            args.web_dir.display()
        ));
    }
    let (token, observer_token) = tokens(given_token, &args)?;
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .map_err(|e| {
            format!(
                "cannot listen on {}: {e} (is another bridge running? use --listen)",
                args.listen
            )
        })?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let robot_model = tcpcal_robot::RobotModel::resolve(&args.robot_model, |path| {
        std::fs::read_to_string(path).map_err(|e| e.to_string())
    })
    .map_err(|e| format!("--robot-model: {e}"))?;
    let motion = match &args.motion_config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            motion_config_for(&robot_model, &text)
                .map_err(|e| format!("{} is not a motion configuration: {e}", path.display()))?
        }
        None => robot_model.motion_config(),
    };
    check_limits(&args)?;
    let cell = match &args.cell {
        None => None,
        Some(path) => Some(load_cell(path)?),
    };
    let data_dir = args.data_dir.clone().or_else(|| {
        args.session_dir.as_ref().map(|s| {
            s.parent()
                .unwrap_or(std::path::Path::new("."))
                .join("tcpcal-data")
        })
    });
    let mut services = tcpcal_bridge::start_services(&tcpcal_bridge::ServiceOptions {
        robot: args.robot.clone(),
        camera: args.camera.clone(),
        fps: args.camera_fps,
        session_dir: args.session_dir.clone(),
        data_dir: data_dir.clone(),
        session_retention: tcpcal_bridge::log::Retention::new(
            args.session_retention_days,
            args.session_log_max_mb,
        ),
        log_frames: args.log_frames,
        seed: args.seed,
        twin_speed: args.twin_speed,
        cell,
        link: tcpcal_bridge::LinkConfig::default(),
        motion,
        robot_model: robot_model.clone(),
        camera_response: args.camera_response.clone(),
    })?;
    services.plant = start_plant(&args, &services, &robot_model)?;
    let config = Arc::new(Config {
        web_dir: args.web_dir,
        token: token.clone(),
        extra_origins: args.allow_origin,
        test_hooks: args.test_hooks,
        observer_binning: args.observer_binning,
        observer_max_kbps: args.observer_max_kbps,
        max_connections: args.max_connections,
        write_timeout: tcpcal_bridge::DEFAULT_WRITE_TIMEOUT,
        session: tcpcal_bridge::SessionLimits::default(),
        observer_token: observer_token.clone(),
        loopback_observers_open: !args.observer_link_everywhere,
        tls: tls.clone(),
    });
    let scheme = if tls.is_some() { "https" } else { "http" };
    // Printed before the address, so that whoever waits for the address has them.
    if let Some(t) = &tls {
        println!(
            "TLS certificate SHA-256 fingerprint: {}",
            t.fingerprint_sha256
        );
        println!("TLS public key SHA-256 (base64): {}", t.spki_sha256_base64);
    }
    println!(
        "tcpcal-bridge {} listening on {scheme}://{addr}/",
        env!("CARGO_PKG_VERSION")
    );
    println!(
        "robot model: {} ({}); the controller must report $TRAFONAME[] with {:?}",
        robot_model.name, robot_model.display_name, robot_model.trafoname
    );
    match &services.store {
        Some(store) => println!("tool history: {}", store.path().display()),
        None => println!("tool history: off (give --data-dir DIR to keep one)"),
    }
    println!("operator: {scheme}://{addr}/#token={token}");
    println!("observers (read-only): {scheme}://{addr}/#observer={observer_token}");
    if !args.observer_link_everywhere {
        println!("(pages on this machine may watch without the observer link: {scheme}://{addr}/)");
    }
    println!(
        "robot: {}; camera: {}",
        services.robot.description(),
        services
            .camera
            .as_ref()
            .map(|c| c.info.source.as_str())
            .unwrap_or("none")
    );
    if config.test_hooks {
        println!("test hooks on: /test/ground-truth, /test/move-log (never use in production)");
    }
    // Both handlers are in place before the line that says they are (a signal sent right
    // after it must stop the bridge cleanly, not kill it).
    let listen = |kind, name| signal(kind).map_err(|e| format!("cannot listen for {name}: {e}"));
    let signals = (
        listen(SignalKind::terminate(), "SIGTERM")?,
        listen(SignalKind::interrupt(), "SIGINT")?,
    );
    println!("press Ctrl-C (or send SIGTERM) to stop");
    let stopped_by = Arc::new(std::sync::OnceLock::new());
    let shutdown = {
        let stopped_by = stopped_by.clone();
        async move {
            let _ = stopped_by.set(stop_signal(signals).await);
        }
    };
    serve(listener, config, services.clone(), shutdown).await;
    let signal = stopped_by.get().copied().unwrap_or("unknown");
    tcpcal_bridge::shutdown(&services, signal).await;
    println!("tcpcal-bridge stopped ({signal})");
    Ok(())
}
